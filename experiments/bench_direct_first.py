"""Anytime solver with an RPP model: the paper's order (RPP first) vs the direct sequence first.

Solves problems 3 and 6 of experiments/bench_anytime.py (out/bench_anytime3) three times each in
one process (direct_first False / True / False; the first call also computes the grasps) with a
random-initialised RPP + PCE model (tests/solver_model.write_test_model(rpp=True)).

    .venv/bin/python experiments/bench_direct_first.py
"""

from dataclasses import replace

from mjx_reorient.learn.infer import load_model
from mjx_reorient.search.dispatch import solve
from mjx_reorient.search.solvers import SolverConfig
from mjx_reorient.world.problem import load_problem

m = load_model("out/issue12/model_rpp_random")
for seed in (3, 6):
    p = load_problem(f"out/bench_anytime3/p{seed}.json")
    for df in (False, True, False):
        c = SolverConfig(budget=30)
        c = replace(c, priority=replace(c.priority, direct_first=df))
        plan = solve(p, "anytime", c, m)
        st = plan.stats
        print(
            seed,
            "direct_first",
            df,
            plan.status,
            plan.cost,
            round(plan.first_solution_s or -1, 2),
            round(plan.time_s, 1),
            st.get("order"),
            round(st.get("order_s", -1), 2),
            flush=True,
        )
