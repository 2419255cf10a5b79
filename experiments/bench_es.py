"""The Exhaustive Solver on random problems: time, plans run, cost, and physics-execution success.

    python experiments/bench_es.py --seeds 0 1 2 3 4 --budget 120 --out out/bench_es.json

Each problem is ``sample_problem(seed)`` (a random library object, random start and goal resting
poses, 5 clutter items). ES traverses the candidate set with real IK and OMPL planning; the plan
is then checked kinematically (``check_plan``) and executed in MuJoCo physics (``execute_plan``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

from mjx_reorient.motion.execution import ExecConfig, execute_plan
from mjx_reorient.motion.plan import check_plan, save_plan
from mjx_reorient.search.solvers import SolverConfig, solve_es
from mjx_reorient.world.problem import sample_problem


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--budget", type=float, default=120.0)
    ap.add_argument("--max-grasps", type=int, default=4)
    ap.add_argument("--planner", default="rrtconnect")
    ap.add_argument("--out", default="out/bench_es.json")
    args = ap.parse_args()
    out_dir = Path(args.out).with_suffix("")
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for seed in args.seeds:
        prob = sample_problem(seed)
        t0 = time.perf_counter()
        plan = solve_es(
            prob,
            SolverConfig(
                budget=args.budget, max_grasps=args.max_grasps, planner=args.planner, seed=seed
            ),
        )
        wall = time.perf_counter() - t0
        row = {
            "seed": seed,
            "object": prob.object_source.get("library"),
            "status": plan.status,
            "time_s": wall,
            "first_solution_s": plan.first_solution_s,
            "sequences": plan.stats.get("n_sequences"),
            "segments": plan.stats.get("n_segments"),
            "transits": plan.stats.get("n_transits"),
            "cost": plan.cost,
            "n_reorientations": len(plan.reorientation_poses),
            "reason": plan.reason,
        }
        if plan.status == "solved":
            save_plan(plan, out_dir / f"plan_{seed}.json", prob)
            rep = check_plan(plan, prob)
            ex = execute_plan(plan, prob, ExecConfig())
            row.update(
                check_ok=rep.ok,
                exec_success=ex.success,
                exec_pos_err_mm=1000 * ex.pos_err,
                exec_rot_err_deg=float(ex.rot_err * 57.29578),
                exec_reason=ex.reason,
            )
        rows.append(row)
        print(json.dumps(row), flush=True)
    summary = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "date": time.strftime("%Y-%m-%d"),
        "args": vars(args),
        "rows": rows,
    }
    Path(args.out).write_text(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
