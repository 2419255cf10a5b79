"""Pruning slack of the anytime solver: costs and times of prune_slack 0.1, 0.5, 1.0 on problems 1, 5.

One process, problems of out/bench_anytime3 (experiments/bench_anytime.py), the stage-I PCE.

    .venv/bin/python experiments/bench_prune_slack.py
"""

from dataclasses import replace

from mjx_reorient.learn.infer import load_model
from mjx_reorient.search.dispatch import solve
from mjx_reorient.search.solvers import SolverConfig
from mjx_reorient.world.problem import load_problem

m = load_model("runs/pce_r6_mse/model")
for seed in (1, 5):
    p = load_problem(f"out/bench_anytime3/p{seed}.json")
    for slack in (0.1, 0.5, 1.0):
        c = SolverConfig(budget=30)
        c = replace(c, priority=replace(c.priority, prune_slack=slack))
        plan = solve(p, "anytime", c, m)
        print(
            seed,
            slack,
            plan.cost,
            round(plan.first_solution_s or -1, 2),
            round(plan.time_s, 1),
            plan.stats["n_sequences"],
            plan.anytime.tolist(),
            flush=True,
        )
