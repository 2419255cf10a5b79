"""The fast RPP's training pool: per problem, its candidate features and its full reward table.

A problem of the pool is :func:`~mjx_reorient.learn.episodes.pool_problem` (a library object of
the ``train`` split in a cluttered scene; seeds disjoint from every evaluation set). For it,
:func:`build_table_entry` takes what the anytime solver itself would see:

* the solver's candidate set (``candidate_poses(m, n, seed=0)``, goal last) and its grasp table
  (:class:`~mjx_reorient.motion.grasp_table.GraspTable`: hand free at each pose, the
  ``grasps_per_pose`` best grasps shared by two poses with collision-free IK at both);
* every grasp pair of every candidate the first pass would price (the direct sequence's
  ``g_0``; ``g_0 x g_I`` for a reorientation), and the tcp poses of their segments, deduplicated
  as the chain book keys them, so that ONE batched PCE call prices every pair of the problem;
* the candidates' features (:func:`~mjx_reorient.learn.rpp_feat.candidate_features`).

:func:`reward_table` turns a PCE's predictions into the stage II reward of every candidate (the
episode reward of :func:`~mjx_reorient.learn.episodes.reward` of its cheapest pair; candidates
with no pair fail). Entries are cached as ``.npz`` files keyed by split, seed and
:data:`POOL_VERSION`.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from mjx_reorient.batch.encoding import encode
from mjx_reorient.errors import InvalidProblem
from mjx_reorient.geometry import pose_to_matrix
from mjx_reorient.learn.episodes import pool_problem, reward
from mjx_reorient.learn.rpp_feat import candidate_features
from mjx_reorient.motion.grasp_table import GraspTable
from mjx_reorient.motion.ik import tcp_pose
from mjx_reorient.motion.planning import PlannerConfig
from mjx_reorient.motion.sequence import SequenceConfig, Sequencer

__all__ = ["POOL_VERSION", "build_table_entry", "load_entry", "reward_table", "K_MAX"]

POOL_VERSION = 1
"""Bumped when an entry's content changes."""
K_MAX = 31
"""Rows of the padded reward table (m * n + 1 for m = 5, n = 6)."""


def build_table_entry(
    seed: int, split: str = "train", m: int = 5, n: int = 6, grasps: int = 6, deadline_s=60.0
) -> dict | None:
    """The entry of pool problem ``seed`` (module docstring), or None when the problem cannot be
    sampled or has no usable grasp at its start or goal. Arrays: ``feats`` (K, F), ``pair_cand``
    (Q,), ``pair_segs`` (Q, 4) rows of the segment arrays (-1: none), ``seg_a`` / ``seg_b``
    (R, 4, 4) tcp poses, ``seg_carry`` (R,), ``extents`` (3,)."""
    t0 = time.perf_counter()
    try:
        prob = pool_problem(seed, split)
    except InvalidProblem:
        return None
    seq_cfg = SequenceConfig()
    seq_cfg = replace(seq_cfg, planner=PlannerConfig(seed=0))
    sq = Sequencer(prob, seq_cfg)
    table = GraspTable(sq, seq_cfg.max_grasp_width)
    cands = prob.candidate_poses(m, n, 0)
    goal = len(cands) - 1
    if not (table.mask("start", prob.start_pose).any() and table.mask(goal, cands[goal]).any()):
        return None
    end = t0 + deadline_s
    t_cur = tcp_pose(sq.scene, sq.q_start)
    rows: dict = {}
    seg_a, seg_b, seg_c = [], [], []

    def seg(key, a, b, carry) -> int:
        if key not in rows:
            rows[key] = len(seg_c)
            seg_a.append(a), seg_b.append(b), seg_c.append(carry)
        return rows[key]

    def world(g, k):
        pose = prob.start_pose if k == "start" else cands[k]
        return pose_to_matrix(pose) @ np.asarray(table.grasps.tcp[g])

    pc, ps = [], []
    for k in [goal, *range(goal)]:
        if not table.mask(k, cands[k]).any():
            continue
        g0s, _ = table.top(("start", k), grasps, end)
        gis = [None] if k == goal else (table.top((k, goal), grasps, end)[0] if g0s else [])
        for g0 in g0s:
            s1 = seg(("pick", g0), t_cur, world(g0, "start"), 0.0)
            s2 = seg(("place0", g0, k), world(g0, "start"), world(g0, k), 1.0)
            for gi in gis:
                if gi is None:
                    pc.append(k), ps.append([s1, s2, -1, -1])
                    continue
                s3 = seg(("pick-i", g0, k, gi), world(g0, k), world(gi, k), 0.0)
                s4 = seg(("place-i", k, gi), world(gi, k), world(gi, goal), 1.0)
                pc.append(k), ps.append([s1, s2, s3, s4])
    eye = np.zeros((0, 4, 4))
    return {
        "seed": np.asarray(seed),
        "n_cand": np.asarray(len(cands)),
        "feats": candidate_features(prob, cands, table.grasps, m, n),
        "pair_cand": np.asarray(pc, int),
        "pair_segs": np.asarray(ps, int).reshape(-1, 4),
        "seg_a": np.asarray(seg_a) if seg_a else eye,
        "seg_b": np.asarray(seg_b) if seg_b else eye,
        "seg_carry": np.asarray(seg_c, np.float32),
        "extents": np.asarray(prob.obj.mesh.extents, float),
        "build_s": np.asarray(time.perf_counter() - t0),
    }


def entry_path(cache_dir, split: str, seed: int) -> Path:
    return Path(cache_dir) / f"v{POOL_VERSION}_{split}_{int(seed)}.npz"


def load_entry(cache_dir, split: str, seed: int, build: bool = True) -> dict | None:
    """The cached entry (built and written when missing and ``build``); None: not usable (a
    marker file remembers it)."""
    path = entry_path(cache_dir, split, seed)
    skip = path.with_suffix(".none")
    if path.is_file():
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    if skip.is_file() or not build:
        return None
    e = build_table_entry(seed, split)
    path.parent.mkdir(parents=True, exist_ok=True)
    if e is None:
        skip.write_text("")
        return None
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, **e)
    tmp.replace(path)
    return e


def reward_table(entry: dict, seg_cost: np.ndarray, fail_threshold: float, **kw) -> np.ndarray:
    """(K,) stage II rewards of the entry's candidates from predicted segment costs ``seg_cost``
    (R,): each candidate's cheapest pair, a failure when it has none or a segment is predicted at
    or above ``fail_threshold``."""
    k = int(entry["n_cand"])
    segc = np.append(np.asarray(seg_cost, float), 0.0)
    ok_seg = np.append(np.asarray(seg_cost) < fail_threshold, True)
    ps = entry["pair_segs"]
    cost = 10.0 * segc[ps].sum(1)
    ok = ok_seg[ps].all(1)
    best = np.full(k, np.inf)
    for c, v, o in zip(entry["pair_cand"], cost, ok, strict=True):
        if o and v < best[c]:
            best[c] = v
    succ = np.isfinite(best)
    return reward(succ, np.where(succ, best, 0.0), **kw)


def segment_inputs(entry: dict, encoding: str) -> np.ndarray:
    """(R, D) PCE inputs of the entry's segments."""
    r = len(entry["seg_carry"])
    ext = np.broadcast_to(entry["extents"], (r, 3))
    return encode(entry["seg_a"], entry["seg_b"], entry["seg_carry"], ext, encoding)
