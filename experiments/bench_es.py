"""The Exhaustive Solver on random problems: time, plans run, cost, and physics-execution success.

    python experiments/bench_es.py --seeds 0 1 2 3 4 --budget 120 --out out/bench_es.json

Each problem is ``sample_graspable_problem(seed)`` (a random library object, random start and goal
resting poses, 5 clutter items, resampled from sub-seeds until a usable grasp exists at the start
and at the goal; ``--problems unrestricted`` gives ``sample_problem(seed)``, the set before issue 9).
ES traverses the candidate set with real IK and OMPL planning; the plan is then checked
kinematically (``check_plan``) and executed in MuJoCo physics (``execute_plan``). The summary
records the git commit the code came from, so the physics criterion used is known.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import time
from pathlib import Path

from mjx_reorient.motion.check import check_plan
from mjx_reorient.motion.collision import DEFAULT_PADDING
from mjx_reorient.motion.execution import ExecConfig, execute_plan
from mjx_reorient.motion.grasps import GraspConfig
from mjx_reorient.motion.plan import save_plan
from mjx_reorient.motion.problems import sample_graspable_problem
from mjx_reorient.search.solvers import SolverConfig, solve_es
from mjx_reorient.world.problem import sample_problem


def _commit() -> str:
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True
        )
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--", "../mjx_reorient"],
            capture_output=True,
            text=True,
        )
        return out.stdout.strip() + (" (+ uncommitted changes)" if dirty.stdout.strip() else "")
    except OSError:
        return "unknown"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--budget", type=float, default=120.0)
    ap.add_argument("--max-grasps", type=int, default=4)
    ap.add_argument("--planner", default="rrtconnect")
    ap.add_argument("--problems", choices=("graspable", "unrestricted"), default="graspable")
    ap.add_argument(
        "--no-balance-rays",
        action="store_true",
        help="ES's grasps without GraspConfig.balance_rays",
    )
    ap.add_argument("--out", default="out/bench_es.json")
    args = ap.parse_args()
    out_dir = Path(args.out).with_suffix("")
    out_dir.mkdir(parents=True, exist_ok=True)
    grasps_cfg = None
    if args.no_balance_rays:
        grasps_cfg = GraspConfig(
            hand_margin=DEFAULT_PADDING + 0.001, pregrasp_distance=0.08, balance_rays=False
        )
    rows = []
    for seed in args.seeds:
        if args.problems == "graspable":
            prob = sample_graspable_problem(seed)
        else:
            prob = sample_problem(seed)
        t0 = time.perf_counter()
        plan = solve_es(
            prob,
            SolverConfig(
                budget=args.budget,
                max_grasps=args.max_grasps,
                planner=args.planner,
                seed=seed,
                grasps=grasps_cfg,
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
            "failures_by_kind": plan.stats.get("failures_by_kind"),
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
    solved = [r for r in rows if r["status"] == "solved"]
    summary = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "date": time.strftime("%Y-%m-%d"),
        "commit": _commit(),
        "args": vars(args),
        "n": len(rows),
        "solved": len(solved),
        "check_ok": sum(bool(r.get("check_ok")) for r in solved),
        "exec_success": sum(bool(r.get("exec_success")) for r in solved),
        "median_time_s": statistics.median(r["time_s"] for r in rows) if rows else None,
        "median_first_solution_s": (
            statistics.median(r["first_solution_s"] for r in solved) if solved else None
        ),
        "rows": rows,
    }
    print(json.dumps({k: v for k, v in summary.items() if k != "rows"}), flush=True)
    Path(args.out).write_text(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
