"""Benchmark of the IK solvers and of the grasp planner.

Prints a small table:

* IK on random reachable targets (FK of uniform random joint configurations): success rate, mean
  starts tried, solves per second, for ``mink`` (one target at a time) and ``dls`` (one target at
  a time, and all targets in one :func:`solve_ik_batch` call).
* IK on grasp targets: the collision-free posed grasps of sampled problems at their start pose
  (not every grasp is reachable, so this is a property of the scenes, not only of the solver).
* Grasp planning: time per object for the object-frame grasps (every library object, cold cache,
  the one-off hand-model build included) and for filtering them at a pose.

Usage::

    .venv/bin/python experiments/bench_ik.py [--n-targets 200] [--n-seeds 8] [--n-problems 10]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mjx_reorient.motion import grasps, ik
from mjx_reorient.world import library, robot
from mjx_reorient.world.problem import sample_problem


def _ik_row(name, fn, targets, q_init):
    t0 = time.perf_counter()
    res = fn(targets, q_init)
    dt = time.perf_counter() - t0
    ok = np.array([r.success for r in res])
    tried = np.mean([r.seeds_tried for r in res])
    pos = max((r.pos_err for r in res if r.success), default=float("nan"))
    return name, len(res), ok.mean(), tried, len(res) / dt, pos


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-targets", type=int, default=200)
    ap.add_argument("--n-seeds", type=int, default=8)
    ap.add_argument("--n-problems", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    model = robot.load_model()
    rng = np.random.default_rng(args.seed)
    q = rng.uniform(robot.JOINT_LOWER, robot.JOINT_UPPER, size=(args.n_targets, 7))
    targets = robot.dh_forward_kinematics(q)
    mink_cfg = ik.IKConfig(solver="mink", n_seeds=args.n_seeds)
    dls_cfg = ik.IKConfig(solver="dls", n_seeds=args.n_seeds)
    ik.solve_ik(model, targets[0], config=mink_cfg)  # imports and caches outside the timing

    def one_by_one(cfg):
        return lambda t, q0: [ik.solve_ik(model, x, q0, cfg) for x in t]

    rows = [
        _ik_row("mink, one by one", one_by_one(mink_cfg), targets, robot.HOME_Q),
        _ik_row("dls, one by one", one_by_one(dls_cfg), targets, robot.HOME_Q),
        _ik_row(
            "dls, solve_ik_batch",
            lambda t, q0: ik.solve_ik_batch(model, t, q0, dls_cfg),
            targets,
            robot.HOME_Q,
        ),
    ]

    # Grasp targets of sampled problems.
    planner = grasps.AntipodalGraspPlanner()
    grasp_targets = []
    for s in range(args.n_problems):
        p = sample_problem(args.seed + s)
        posed = grasps.posed_grasps(p, None, p.start_pose, planner.object_grasps(p.obj))
        grasp_targets.append(posed.tcp[:20])
    gt = np.concatenate(grasp_targets) if grasp_targets else np.zeros((0, 4, 4))
    if len(gt):
        rows.append(
            _ik_row(
                "mink, grasp targets",
                lambda t, q0: [ik.solve_ik(model, x, q0, mink_cfg) for x in t],
                gt,
                robot.HOME_Q,
            )
        )
        rows.append(
            _ik_row(
                "dls, grasp targets (batch)",
                lambda t, q0: ik.solve_ik_batch(model, t, q0, dls_cfg),
                gt,
                robot.HOME_Q,
            )
        )

    print(
        f"IK: pos_tol {dls_cfg.pos_tol} m, rot_tol {dls_cfg.rot_tol} rad, q_init = HOME_Q, "
        f"up to {args.n_seeds} random restarts"
    )
    print(
        f"{'case':30s} {'n':>5s} {'success':>8s} {'starts':>7s} {'solves/s':>9s} {'max pos err':>12s}"
    )
    for name, n, ok, tried, rate, pos in rows:
        print(f"{name:30s} {n:5d} {ok:8.1%} {tried:7.2f} {rate:9.0f} {pos * 1e3:9.3f} mm")

    # Grasp planning per object (cold cache: a fresh config per run defeats the cache).
    names = library.library_names()
    times, counts = [], []
    cfg = grasps.GraspConfig(seed=args.seed + 1000)
    for name in names:
        obj = library.load_library_object(name)
        t0 = time.perf_counter()
        gs = grasps.AntipodalGraspPlanner(cfg).object_grasps(obj)
        times.append(time.perf_counter() - t0)
        counts.append(len(gs))
    times, counts = np.array(times), np.array(counts)
    posed_times, posed_in, posed_out = [], [], []
    for s in range(args.n_problems):
        p = sample_problem(args.seed + s)
        gs = planner.object_grasps(p.obj)
        grasps.posed_grasps(p, None, p.goal_pose, gs)  # builds the scene's hand model once
        t0 = time.perf_counter()
        out = grasps.posed_grasps(p, None, p.start_pose, gs)
        posed_times.append(time.perf_counter() - t0)
        posed_in.append(len(gs))
        posed_out.append(len(out))
    print()
    print(f"Grasp planning over {len(names)} library objects (max {cfg.max_grasps} grasps each):")
    print(
        f"  object grasps: {np.mean(times) * 1e3:.0f} ms mean, {np.median(times) * 1e3:.0f} ms median, "
        f"{times.max() * 1e3:.0f} ms max; grasps per object median {np.median(counts):.0f}, "
        f"objects with < 20 grasps: {int((counts < 20).sum())}"
    )
    print(
        f"  posed filter ({args.n_problems} sampled problems, start pose, model cached): "
        f"{np.mean(posed_times) * 1e3:.1f} ms mean, {np.max(posed_times) * 1e3:.1f} ms max for "
        f"{np.mean(posed_in):.0f} grasps in, {np.mean(posed_out):.0f} kept on average"
    )


if __name__ == "__main__":
    main()
