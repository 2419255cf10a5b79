"""Issue 17 session 7: solve, check and execute in physics the problems this session changed.

    MJX_REORIENT_CACHE=$(mktemp -d) .venv/bin/python experiments/issue17_s7_physics.py
(novel_dev2 n023_lumpy, n001_bottle; out/s7x/set from experiments/novel_problems.py, see
BENCHMARKS.md "Issue 17 unsolved, session 7"); rest_check False for the goals refused since.
"""

from mjx_reorient.motion.check import check_plan
from mjx_reorient.motion.execution import ExecConfig, execute_plan
from mjx_reorient.search.dispatch import solve
from mjx_reorient.search.solvers import SolverConfig
from mjx_reorient.world.problem import load_problem

for path, rc in [
    ("experiments/problems/novel_dev2/problems/n023_lumpy.json", True),
    ("out/s7x/set/problems/n099_slab.json", True),
    ("out/s7x/set/problems/n114_bottle.json", True),
    ("out/s7x/set/problems/n091_lumpy.json", False),
    ("experiments/problems/novel_dev2/problems/n001_bottle.json", False),
]:
    p = load_problem(path)
    plan = solve(p, "anytime", SolverConfig(budget=10.0, rest_check=rc))
    if plan.status != "solved":
        print(path, plan.status, plan.reason[:100])
        continue
    ok = check_plan(plan, p).ok
    r = execute_plan(plan, p, ExecConfig())
    print(
        path.split("/")[-1],
        f"rest_check={rc} first {plan.first_solution_s:.2f}s poses {len(plan.reorientation_poses)} check {ok} physics {r.success}: {r.reason[:230]}",
        flush=True,
    )
