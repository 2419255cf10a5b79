"""Issue 17: is an unsolved problem impossible for this hand, or does the solver miss a plan?

    nice -n 10 .venv/bin/python experiments/issue17_unsolved.py \\
        experiments/problems/novel_dev/problems/n009_lumpy.json [--dense] [--approach-up 0.1 0.6]

An offline probe, no budget. Per problem and grasp setting (the default grasps; ``--dense``:
4x the surface samples, 24 approaches per contact pair; ``--approach-up``: the largest upward
component of an approach the hand filter keeps):

1. *Table graph*: every resting orientation of the object's hull (unmerged, not capped), the
   start's and the goal's own; each tested once for the grasps with a free hand against the table
   (the object far from the clutter: an upper bound of the grasps usable at any yaw and x-y of it).
   Breadth-first from the start's free grasps ``S`` to the goal's ``G`` through bases sharing
   grasps: the fewest intermediate poses any chain needs (0: direct, 1: a bridge), or none at any
   depth (then no regrasp sequence through resting poses exists for this hand and grasp set).
2. *Real poses* (``--real``): for the bases of the shortest chains, each placed at the start's
   x-y, the goal's x-y and free spots x ``--yaws`` yaws with the clutter, the grasps free at the
   real pose, then collision-free IK (the solver's batched IK, restarts on) of the shared ones:
   how many poses bridge start and goal with grasps the arm reaches at both poses of each carry.
"""

from __future__ import annotations

import argparse
import time
from collections import deque
from pathlib import Path

import numpy as np


def _setup(path: Path, overrides: dict):
    from mjx_reorient.motion.grasp_table import GraspTable
    from mjx_reorient.motion.sequence import Sequencer
    from mjx_reorient.world.problem import load_problem

    p = load_problem(path)
    sq = Sequencer(p)
    cfg = GraspTable.default_config(sq, **overrides)
    return p, sq, GraspTable(sq, sq.config.max_grasp_width, cfg)


def _all_bases(p):
    from mjx_reorient.geometry import pose_to_matrix
    from mjx_reorient.world.placements import resting_height, resting_orientations

    faces = resting_orientations(p.obj, p.table.height)
    rots = [pose_to_matrix(p.start_pose)[:3, :3], pose_to_matrix(p.goal_pose)[:3, :3]]
    rots += list(faces.rotations)
    heights = np.array([resting_height(p.obj, r, p.table.height) for r in rots])
    return np.asarray(rots), heights


def shortest(s_mask, g_mask, t) -> tuple[int | None, list[list[int]]]:
    """Fewest intermediate bases from ``S`` to ``G`` through ``t`` (B, G) and every shortest
    chain (lists of base rows, up to 20); (None, []) when no chain exists."""
    if (s_mask & g_mask).any():
        return 0, [[]]
    b = len(t)
    share = (t.astype(np.float32) @ t.T.astype(np.float32)) > 0
    first = (t & s_mask).any(1)
    last = (t & g_mask).any(1)
    dist = np.full(b, -1)
    parents: list[list[int]] = [[] for _ in range(b)]
    q = deque()
    for i in np.flatnonzero(first):
        dist[i] = 1
        q.append(i)
    while q:
        i = q.popleft()
        for j in np.flatnonzero(share[i]):
            if j == i:
                continue
            if dist[j] < 0:
                dist[j] = dist[i] + 1
                q.append(j)
            if dist[j] == dist[i] + 1:
                parents[j].append(int(i))
    ends = [i for i in np.flatnonzero(last) if dist[i] > 0]
    if not ends:
        return None, []
    d = int(min(dist[i] for i in ends))

    def back(i):
        if dist[i] == 1:
            return [[int(i)]]
        return [c + [int(i)] for par in parents[i] for c in back(par)][:20]

    chains = [c for i in ends if dist[i] == d for c in back(i)][:20]
    return d, chains


def real_poses(p, sq, table, rot, h, n_yaws: int, need: list[np.ndarray]):
    """Poses of base ``rot`` (start x-y, goal x-y, free spots x yaws) with, for each mask of
    ``need``, the count of grasps free at the pose and in it, then reachable by IK at both poses
    of the carry: [(pose, [(free, reachable)])]."""
    from mjx_reorient.geometry import matrix_to_pose
    from mjx_reorient.search.candidates import CandidateConfig, _clutter_xy, _spots

    cfg = CandidateConfig(n_spots=6)
    support = p.obj.support - p.obj.com
    radius = float(np.linalg.norm(support[:, :2], axis=1).max()) + cfg.clearance
    boxes = _clutter_xy(p, cfg.clearance)
    spots = [p.start_pose[:2], p.goal_pose[:2], *_spots(p, radius, cfg, boxes)]
    out = []
    for xy in spots:
        for k in range(n_yaws):
            a = 2 * np.pi * k / n_yaws
            rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
            t = np.eye(4)
            t[:3, :3], t[:3, 3] = rz @ rot, [xy[0], xy[1], h]
            pose = matrix_to_pose(t)
            m = table.mask(("probe", len(out)), pose)
            row = []
            for end_pose, end_mask in need:
                sh = m & end_mask
                reach = 0
                if sh.any():
                    rank = np.asarray(table.grasps.quality, float)
                    rows = table.filter.select(end_pose, sh, rank, 4, poses=(pose,))
                    reach = int(len(rows))
                row.append((int(sh.sum()), reach))
            out.append((pose, row))
    return out


def probe(path: Path, overrides: dict, real: bool, n_yaws: int) -> str:
    t0 = time.perf_counter()
    p, sq, table = _setup(path, overrides)
    s_m = table.mask("start", p.start_pose)
    g_m = table.mask("goal", p.goal_pose)
    rots, heights = _all_bases(p)
    from mjx_reorient.search.candidates import _table_masks

    t = _table_masks(table, rots, heights)
    d, chains = shortest(s_m, g_m, t)
    line = (
        f"{path.stem} {overrides or 'default'} grasps={len(table.grasps.width)} "
        f"S={int(s_m.sum())} G={int(g_m.sum())} bases={len(rots)} "
        f"S_bases={int((t & s_m).any(1).sum())} G_bases={int((t & g_m).any(1).sum())} "
        f"min_intermediate={'none' if d is None else d} chains={chains[:4]}"
    )
    if real and d is not None and d >= 1:
        found = []
        for c in chains[:6]:
            if len(c) != 1:
                break
            b = c[0]
            res = real_poses(
                p, sq, table, rots[b], heights[b], n_yaws, [(p.start_pose, s_m), (p.goal_pose, g_m)]
            )
            ok = [r for _, r in res if all(x[1] > 0 for x in r)]
            free = [r for _, r in res if all(x[0] > 0 for x in r)]
            found.append(f"base{b}: {len(res)} poses, {len(free)} share free, {len(ok)} reach")
        line += " real: " + "; ".join(found)
    return line + f" ({time.perf_counter() - t0:.1f} s)"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problems", type=Path, nargs="+")
    ap.add_argument("--dense", action="store_true", help="also 4x samples, 24 approaches")
    ap.add_argument("--approach-up", type=float, nargs="+", default=[0.1])
    ap.add_argument("--real", action="store_true", help="real poses with clutter and IK")
    ap.add_argument("--yaws", type=int, default=12)
    args = ap.parse_args(argv)
    settings = []
    for up in args.approach_up:
        base = {} if up == 0.1 else {"max_approach_up": up}
        settings.append(base)
        if args.dense:
            settings.append({**base, "n_surface_samples": 4000, "n_approach": 24})
    for f in args.problems:
        for s in settings:
            print(probe(f, s, args.real, args.yaws), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
