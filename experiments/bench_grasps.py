"""Grasp coverage and per-pose grasp time over the object library, new generator vs. the old one.

    python experiments/bench_grasps.py --out out/bench_grasps.json [--objects box_04 mug_00]

For every library object and every stable placement (random yaw, random position in the
sampler's reach) that a hand could close on from above (the part more than 1 cm above the table
is at most 7 cm across in some horizontal direction, and the object is at least 1.5 cm tall),
the pose counts as covered if at least one grasp is collision-free (hand vs. table, clutter and
object along the approach) and reachable by collision-free IK, in an empty scene and with 5
clutter items (the clutter of ``sample_problem`` for that object, the pose moved to the
placement; a placement that overlaps the clutter is redrawn).

* new: :func:`mjx_reorient.motion.grasp_filter.pose_grasps` (surface sampler, per-pose filter,
  IK in quality order, cap after the filters);
* old (``GraspConfig.legacy()``): the generator before issue 9 (convex pieces, 8 approaches,
  one 10 mm depth, 200 grasps per object by quality), :func:`~mjx_reorient.motion.grasps.posed_grasps`
  (MuJoCo hand check at the pose), then the same IK in quality order until one succeeds.

Times per pose are wall-clock with the object's grasps already computed (their one-off cost per
object is reported separately, and each scene's checkers are built before the clock starts):
``new_first_ms`` is ``pose_grasps`` stopping at the first usable grasp and ``old_ms`` the old
filter plus IK to the first usable grasp (every pose); on every ``--time-every``-th pose also
``new_ms``, ``pose_grasps`` with the default cap (8 grasps, each IK-checked), and
``new_free_ms``, the collision filtering alone. ``*_cpu_ms`` are the same as process CPU time
(less inflated than wall time on a loaded machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from mjx_reorient.errors import InvalidProblem
from mjx_reorient.motion import grasp_filter, grasps
from mjx_reorient.world import library, placements
from mjx_reorient.world.problem import Problem, Table, sample_problem, validate_problem

LIP = 0.01
"""Height [m] above the table of the part that must fit in the hand."""
MAX_ACROSS = 0.07
"""Largest width [m] of that part, in its narrowest horizontal direction."""
MIN_HEIGHT = 0.015
"""Shortest object [m] counted."""


def closable_from_above(obj, pose, table_height: float = 0.0) -> bool:
    """The issue's test: object >= 1.5 cm tall, the part above 1 cm <= 7 cm across somewhere."""
    mesh = obj.mesh.copy()
    t = np.eye(4)
    t[:3, :3] = Rotation.from_quat(pose[3:], scalar_first=True).as_matrix()
    t[:3, 3] = pose[:3]
    mesh.apply_transform(t)
    v = np.asarray(mesh.vertices)
    if v[:, 2].max() - table_height < MIN_HEIGHT:
        return False
    # Vertices of the part above the plane: mesh vertices above it and edge crossings.
    z0 = table_height + LIP
    edges = v[np.asarray(mesh.edges_unique)]  # (E, 2, 3)
    za, zb = edges[:, 0, 2] - z0, edges[:, 1, 2] - z0
    cross = za * zb < 0
    f = (za[cross] / (za[cross] - zb[cross]))[:, None]
    hits = edges[cross, 0] + f * (edges[cross, 1] - edges[cross, 0])
    pts = np.concatenate([v[v[:, 2] >= z0], hits])[:, :2]
    if len(pts) == 0:
        return False
    ang = np.linspace(0, np.pi, 90, endpoint=False)
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    proj = pts @ dirs.T
    return float((proj.max(axis=0) - proj.min(axis=0)).min()) <= MAX_ACROSS


def _pose(sp, k: int, yaw: float, xy) -> np.ndarray:
    r = Rotation.from_euler("z", yaw).as_matrix() @ sp.rotations[k]
    q = Rotation.from_matrix(r).as_quat(scalar_first=True)
    return np.array([xy[0], xy[1], sp.heights[k], *q])


def coverage_poses(obj, sp, seed, i):
    """The coverage benchmark's poses of library object ``i``: per stable placement ``k`` of
    ``sp``, one random yaw and table spot (``default_rng([seed, i])``), kept when a Panda hand
    could close on it from above; yields ``(k, pose)``."""
    rng = np.random.default_rng([seed, i])
    for k in range(len(sp)):
        r, a = rng.uniform(0.40, 0.65), rng.uniform(-0.9, 0.9)
        pose = _pose(sp, k, rng.uniform(-np.pi, np.pi), (r * np.cos(a), r * np.sin(a)))
        if closable_from_above(obj, pose):
            yield k, pose


def _cluttered(name: str, pose: np.ndarray, seeds) -> Problem | None:
    """The clutter of ``sample_problem`` for ``name`` with the object moved to ``pose``'s
    placement (kept at the sampled start position); None if every seed overlaps."""
    for s in seeds:
        try:
            prob = sample_problem(s, object_name=name)
        except InvalidProblem:
            continue
        p = pose.copy()
        p[:2] = prob.start_pose[:2]
        cand = dataclasses.replace(prob, start_pose=p, goal_pose=p)
        try:
            validate_problem(cand)
        except InvalidProblem:
            continue
        return cand
    return None


def _old_covered(problem, obj, pose, legacy_cfg, old_filter) -> tuple[bool, float]:
    t0 = time.perf_counter()
    gs = grasps.object_grasps(obj, legacy_cfg)
    posed = grasps.posed_grasps(problem, obj, pose, gs, legacy_cfg)
    posed = posed.take(np.flatnonzero(posed.width <= 0.07 + 1e-12))
    ok = False
    for a in range(0, len(posed), grasp_filter.IK_CHUNK):
        if old_filter.reachable(pose, posed.index[a : a + grasp_filter.IK_CHUNK]).any():
            ok = True
            break
    return ok, time.perf_counter() - t0


def run_pose(problem, obj, pose, cfg, legacy_cfg, timing: bool) -> dict:
    new_filter = grasp_filter.PoseFilter(problem, obj, cfg)
    old_filter = grasp_filter.PoseFilter(
        problem, obj, legacy_cfg, grasps.AntipodalGraspPlanner(legacy_cfg)
    )
    # Each scene's checkers are built once, before the clock starts.
    _ = (new_filter.hand_checker, new_filter.checker, old_filter.checker)
    grasps._scene_checker(problem, obj, legacy_cfg)
    t0, c0 = time.perf_counter(), time.process_time()
    first = new_filter.grasps_at(pose, max_grasps=1)
    t_first, c_first = time.perf_counter() - t0, time.process_time() - c0
    c0 = time.process_time()
    old_ok, t_old = _old_covered(problem, obj, pose, legacy_cfg, old_filter)
    c_old = time.process_time() - c0
    row = {
        "new": len(first) > 0,
        "old": bool(old_ok),
        "new_first_ms": 1e3 * t_first,
        "old_ms": 1e3 * t_old,
        "new_first_cpu_ms": 1e3 * c_first,
        "old_cpu_ms": 1e3 * c_old,
    }
    if timing:
        t0, c0 = time.perf_counter(), time.process_time()
        new_filter.free(pose)
        row["new_free_ms"] = 1e3 * (time.perf_counter() - t0)
        row["new_free_cpu_ms"] = 1e3 * (time.process_time() - c0)
        new_filter._ik_cache.clear()
        t0, c0 = time.perf_counter(), time.process_time()
        row["new_n"] = len(new_filter.grasps_at(pose))
        row["new_ms"] = 1e3 * (time.perf_counter() - t0)
        row["new_cpu_ms"] = 1e3 * (time.process_time() - c0)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="*", default=None, help="library names (default: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-clutter", action="store_true", help="skip the 5-clutter runs")
    ap.add_argument("--time-every", type=int, default=4, help="full timing on every n-th pose")
    ap.add_argument(
        "--no-balance-rays",
        action="store_true",
        help="new generator without GraspConfig.balance_rays",
    )
    ap.add_argument("--out", default="out/bench_grasps.json")
    args = ap.parse_args()
    cfg = grasps.GraspConfig(balance_rays=not args.no_balance_rays)
    legacy_cfg = grasps.GraspConfig.legacy()
    names = args.objects or library.library_names()
    rows, gen = [], []
    for i, name in enumerate(names):
        obj = library.load_library_object(name)
        t0 = time.perf_counter()
        n_new = len(grasps.object_grasps(obj, cfg))
        t_new = time.perf_counter() - t0
        t0 = time.perf_counter()
        n_old = len(grasps.object_grasps(obj, legacy_cfg))
        t_old = time.perf_counter() - t0
        gen.append({"object": name, "new_s": t_new, "new_n": n_new, "old_s": t_old, "old_n": n_old})
        sp = placements.stable_placements(obj)
        for k, pose in coverage_poses(obj, sp, args.seed, i):
            empty = Problem(obj=obj, start_pose=pose, goal_pose=pose, table=Table())
            timing = len(rows) % args.time_every == 0
            row = {
                "object": name,
                "placement": k,
                "empty": run_pose(empty, obj, pose, cfg, legacy_cfg, timing),
            }
            if not args.no_clutter:
                prob = _cluttered(name, pose, [[args.seed, i, k, j] for j in range(20)])
                if prob is not None:
                    row["clutter"] = run_pose(prob, obj, prob.start_pose, cfg, legacy_cfg, timing)
            rows.append(row)
            print(json.dumps(row), flush=True)

    def share(scene: str, which: str):
        got = [r[scene][which] for r in rows if scene in r]
        return (sum(got), len(got))

    def med(scene: str, key: str):
        got = [r[scene][key] for r in rows if scene in r and key in r[scene]]
        return statistics.median(got) if got else None

    summary = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "date": time.strftime("%Y-%m-%d"),
        "poses": len(rows),
        "coverage_empty_new": share("empty", "new"),
        "coverage_empty_old": share("empty", "old"),
        "coverage_clutter_new": share("clutter", "new"),
        "coverage_clutter_old": share("clutter", "old"),
        "median_ms": {
            f"{s}_{k}": med(s, k)
            for s in ("empty", "clutter")
            for k in (
                "new_ms",
                "new_first_ms",
                "new_free_ms",
                "old_ms",
                "new_cpu_ms",
                "new_first_cpu_ms",
                "new_free_cpu_ms",
                "old_cpu_ms",
            )
        },
        "object_grasps_median_s": {
            "new": statistics.median(g["new_s"] for g in gen),
            "old": statistics.median(g["old_s"] for g in gen),
        },
        "object_grasps_median_n": {
            "new": statistics.median(g["new_n"] for g in gen),
            "old": statistics.median(g["old_n"] for g in gen),
        },
        "uncovered_new": [
            (r["object"], r["placement"], s)
            for r in rows
            for s in ("empty", "clutter")
            if s in r and not r[s]["new"]
        ],
    }
    print(json.dumps(summary), flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({**summary, "objects": gen, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
