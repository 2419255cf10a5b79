"""Issue 17 session 8: solve problems with the anytime solver (10 s budget, the whole budget's best
plan) and save the plans, for ``check`` and ``execute_plans.py``.

    MJX_REORIENT_CACHE=$(mktemp -d) nice -n 10 .venv/bin/python experiments/issue17_s8_plans.py \\
        OUTDIR P.json [P.json ...]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) < 2:
        print("usage: issue17_s8_plans.py OUTDIR P.json [P.json ...]", file=sys.stderr)
        return 2
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.motion.plan import save_plan
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig
    from mjx_reorient.world.problem import load_problem

    out = Path(args[0])
    out.mkdir(parents=True, exist_ok=True)
    for f in map(Path, args[1:]):
        problem = load_problem(f)
        t = time.perf_counter()
        plan = solve(problem, "anytime", SolverConfig(budget=10.0))
        wall = time.perf_counter() - t
        fb = (plan.stats or {}).get("grasp_fallback")
        line = f"{f.stem} {plan.status} wall={wall:.2f} first={plan.first_solution_s} fallback={fb}"
        if plan.status == "solved":
            rep = check_plan(plan, problem)
            line += f" poses={len(plan.reorientation_poses)} check={rep.ok}"
            save_plan(plan, out / f"{f.stem}.anytime.plan.json", problem)
        else:
            line += f" verdict={plan.stats.get('verdict')}"
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
