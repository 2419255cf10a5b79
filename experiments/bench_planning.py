"""Benchmark OMPL planning with the MuJoCo C collision checker in cluttered scenes.

    PYTHONPATH=. .venv/bin/python experiments/bench_planning.py --problems 8 --queries 30

For each of ``--problems`` sampled problems (``sample_problem(seed)``, 5 clutter items) the script
draws ``--queries`` collision-free start/goal pairs. A configuration is *low* (drawn with
probability ``--low-share``) when the tcp is 2-20 cm above the table top, over the table, within
25 cm (xy) of a clutter item or the object, and the hand points down (approach axis within 60 deg
of -z): that is where planning is hard. Otherwise it is uniform over the joint limits. Every query
is planned with RRT-Connect and with RRT (same queries, same seeds), and every returned path is
re-checked densely at 0.01 rad. It also measures collision checks per second (Python loop over
``mj_kinematics`` + ``mj_collision`` vs ``mujoco.batch``).

Prints a table and writes ``--out`` (JSON with the resolved settings and every query's numbers).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from mjx_reorient.motion.collision import CollisionChecker
from mjx_reorient.motion.planning import PlannerConfig, plan_path
from mjx_reorient.world import robot
from mjx_reorient.world.problem import SampleConfig, sample_problem
from mjx_reorient.world.scene import Scene


def _obstacle_xy(problem) -> np.ndarray:
    xy = [c.pose[:2] for c in problem.clutter] + [problem.start_pose[:2]]
    return np.asarray(xy)


def sample_config(
    checker: CollisionChecker, rng: np.random.Generator, low: bool, problem
) -> np.ndarray:
    """A collision-free configuration, uniform or *low* (see the module docstring)."""
    lo, hi = robot.JOINT_LOWER, robot.JOINT_UPPER
    table = problem.table
    obstacles = _obstacle_xy(problem)
    for _ in range(200_000):
        q = rng.uniform(lo, hi)
        if low:
            t = checker.tcp_pose(q)
            z = t[2, 3] - table.height
            if not (0.02 <= z <= 0.20) or t[2, 2] > -0.5:
                continue
            if not table.contains_xy(t[:2, 3]):
                continue
            if np.min(np.linalg.norm(obstacles - t[:2, 3], axis=1)) > 0.25:
                continue
        if checker.is_valid(q):
            return q
    raise RuntimeError("could not sample a valid configuration")


def checks_per_second(checker: CollisionChecker, n: int, seed: int) -> dict:
    """Checks/s of the Python loop and of mujoco.batch on uniform random configurations."""
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.JOINT_LOWER, robot.JOINT_UPPER, size=(n, 7))
    out = {}
    for name, use_batch in (("loop", False), ("batch", True)):
        checker.use_batch = use_batch
        checker.is_valid_batch(qs[:256])  # warm up (the batch builds on first use)
        t = time.perf_counter()
        valid = checker.is_valid_batch(qs)
        out[f"{name}_checks_per_s"] = n / (time.perf_counter() - t)
        out[f"{name}_valid_fraction"] = float(valid.mean())
    checker.use_batch = False
    return out


def summarize(rows: list[dict]) -> dict:
    t = np.array([r["total_time"] for r in rows])
    ok = np.array([r["success"] for r in rows])
    line = np.array([r["straight_line"] for r in rows])
    cost = np.array([r["cost"] for r in rows])
    hard = ~line
    s = {
        "n": len(rows),
        "success_rate": float(ok.mean()),
        "median_ms": 1e3 * float(np.median(t)),
        "p90_ms": 1e3 * float(np.percentile(t, 90)),
        "mean_ms": 1e3 * float(t.mean()),
        "mean_cost_success": float(cost[ok].mean()) if ok.any() else float("nan"),
        "mean_cost_all": float(cost.mean()),
        "straight_line_share": float(line.mean()),
        "n_searched": int(hard.sum()),
        "median_ms_searched": 1e3 * float(np.median(t[hard])) if hard.any() else float("nan"),
        "p90_ms_searched": 1e3 * float(np.percentile(t[hard], 90)) if hard.any() else float("nan"),
        "median_solve_ms_searched": 1e3
        * float(np.median([r["solve_time"] for r in rows if not r["straight_line"]]))
        if hard.any()
        else float("nan"),
        "median_simplify_ms_searched": 1e3
        * float(np.median([r["simplify_time"] for r in rows if not r["straight_line"]]))
        if hard.any()
        else float("nan"),
        "median_checks": float(np.median([r["n_checks"] for r in rows])),
        "repaired": int(sum(r["attempts"] > 1 for r in rows)),
        "statuses": {
            k: int(sum(r["status"] == k for r in rows)) for k in sorted({r["status"] for r in rows})
        },
        "dense_recheck_failures": int(sum(r.get("dense_recheck") is False for r in rows)),
    }
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--problems", type=int, default=8, help="number of sampled problems (seeds 0..)"
    )
    ap.add_argument("--queries", type=int, default=30, help="queries per problem")
    ap.add_argument("--low-share", type=float, default=0.75, help="share of low configurations")
    ap.add_argument("--time-limit", type=float, default=1.0, help="OMPL time limit per query [s]")
    ap.add_argument(
        "--resolution", type=float, default=PlannerConfig.resolution, help="motion check step [rad]"
    )
    ap.add_argument("--padding", type=float, default=0.004, help="collision padding [m]")
    ap.add_argument("--planners", default="rrtconnect,rrt")
    ap.add_argument(
        "--rate-n", type=int, default=20000, help="configurations for the checks/s test"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="out/bench_planning.json")
    args = ap.parse_args()

    planners = args.planners.split(",")
    rng = np.random.default_rng(args.seed)
    results = {p: [] for p in planners}
    rates = []
    t_bench = time.perf_counter()
    for pi in range(args.problems):
        problem = sample_problem(pi, SampleConfig(n_clutter=5))
        scene = Scene(problem)
        checker = CollisionChecker(scene, padding=args.padding, use_batch=False)
        if pi < 2:
            rates.append(checks_per_second(checker, args.rate_n, seed=pi))
        queries = []
        for _ in range(args.queries):
            lows = rng.uniform(size=2) < args.low_share
            a = sample_config(checker, rng, bool(lows[0]), problem)
            b = sample_config(checker, rng, bool(lows[1]), problem)
            queries.append((a, b, int(lows.sum())))
        for planner in planners:
            for qi, (a, b, n_low) in enumerate(queries):
                cfg = PlannerConfig(
                    planner=planner,
                    time_limit=args.time_limit,
                    resolution=args.resolution,
                    seed=1000 * pi + qi,
                )
                r = plan_path(checker, a, b, cfg)
                row = r.to_dict()
                row.update(problem=pi, query=qi, n_low=n_low)
                if r.success:
                    row["dense_recheck"] = bool(checker.check_path(r.path, 0.01))
                results[planner].append(row)
        print(f"problem {pi}: {problem.obj.name}, {len(problem.clutter)} clutter, done", flush=True)

    summary = {p: summarize(rows) for p, rows in results.items()}
    summary_low = {
        p: summarize([r for r in rows if r["n_low"] == 2])
        for p, rows in results.items()
        if any(r["n_low"] == 2 for r in rows)
    }
    rate = {k: float(np.mean([r[k] for r in rates])) for k in rates[0]}
    print()
    print(
        f"{'planner':<11} {'n':>4} {'succ':>6} {'med ms':>7} {'p90 ms':>7} {'cost':>6} {'line':>5} "
        f"{'med ms*':>8} {'p90 ms*':>8} {'repair':>6}  (* = queries that needed a search)"
    )
    for name, table in (("all", summary), ("both low", summary_low)):
        print(f"-- {name} queries")
        for p, s in table.items():
            print(
                f"{p:<11} {s['n']:>4} {s['success_rate']:>6.1%} {s['median_ms']:>7.2f} {s['p90_ms']:>7.2f} "
                f"{s['mean_cost_success']:>6.2f} {s['straight_line_share']:>5.0%} "
                f"{s['median_ms_searched']:>8.2f} {s['p90_ms_searched']:>8.2f} {s['repaired']:>6}  {s['statuses']}"
            )
    print(
        f"collision checks/s: loop {rate['loop_checks_per_s']:,.0f}, mujoco.batch {rate['batch_checks_per_s']:,.0f} "
        f"(uniform random q, {rate['loop_valid_fraction']:.0%} valid)"
    )
    print(f"benchmark wall time {time.perf_counter() - t_bench:.1f} s")

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cfg = replace(PlannerConfig(), time_limit=args.time_limit, resolution=args.resolution)
    out.write_text(
        json.dumps(
            {
                "args": vars(args),
                "planner_config": asdict(cfg),
                "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
                "summary": summary,
                "summary_both_low": summary_low,
                "checks_per_second": rate,
                "queries": results,
            },
            indent=1,
        )
        + "\n"
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
