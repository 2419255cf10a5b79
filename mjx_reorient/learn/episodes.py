"""Episodes of the RPP's training: a pool of problems, their candidates, grasps and clouds.

An episode (the paper's Sec. IV-B) is one problem, a random library object with start and goal
poses from its stable placements in a cluttered scene (:func:`pool_problem`), and one decision:
the policy picks a candidate pose. Everything that does not depend on the networks is computed
once per problem by :func:`build_entry` and cached to disk by :func:`build_pool`:

* the candidates ``candidate_poses(m, n)`` (goal last), padded to ``m * n + 1`` rows with
  ``valid`` marking the real ones (objects with fewer than ``m`` placements have fewer);
* the scene clouds of the start pose and of every candidate (:mod:`mjx_reorient.learn.features`);
* the grasps: ``g_0`` among the best ``max_grasps`` (by quality) that the hand can take both at
  the start and at the candidate, ``g_I`` among the best that it can take at the candidate and
  at the goal (the hand filter of :func:`mjx_reorient.motion.grasps.posed_grasps`);
* for every grasp pair the tcp poses of its segments ``g_cur -> g_0 -> g_0^I -> g_I -> g_I^T``
  (two segments for the goal candidate), so that the PCE prices all pairs of a problem in one
  batched call, whatever PCE (stage II's, or stage III's fine-tuned one) is asked.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mjx_reorient.batch.encoding import encode
from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import pose_to_matrix
from mjx_reorient.learn.features import CloudConfig, group_indices, problem_clouds
from mjx_reorient.motion import grasps as grasplib
from mjx_reorient.motion.collision import DEFAULT_PADDING
from mjx_reorient.motion.costs import FAIL_COST
from mjx_reorient.motion.ik import tcp_pose
from mjx_reorient.world import library, robot
from mjx_reorient.world.problem import Problem, sample_problem
from mjx_reorient.world.scene import Scene

__all__ = [
    "Entry",
    "pool_object",
    "pool_problem",
    "grasp_config",
    "build_entry",
    "build_pool",
    "segment_inputs",
    "best_pairs",
    "pseudo_reward",
    "reward",
]


def pool_object(seed: int, split: str = "train") -> str:
    """The library object of episode seed ``seed`` (drawn from ``split``)."""
    names = library.library_split(split)
    return names[int(np.random.default_rng([int(seed), 7]).integers(len(names)))]


def pool_problem(seed: int, split: str = "train") -> Problem:
    """The problem of episode seed ``seed``: an object of the library ``split``, start and goal
    from its stable placements, 5 clutter items (:func:`~mjx_reorient.world.problem.sample_problem`)."""
    return sample_problem(int(seed), object_name=pool_object(seed, split))


def grasp_config() -> grasplib.GraspConfig:
    """The hand filter the solvers use: its margin exceeds the planner's collision padding."""
    return grasplib.GraspConfig(hand_margin=DEFAULT_PADDING + 0.001)


@dataclass
class Entry:
    """What one problem of the pool needs for training and evaluation (K = m * n + 1 rows)."""

    seed: int
    """Episode seed (the problem is ``pool_problem(seed, split)``)."""
    split: str
    """Library split the object was drawn from."""
    candidates: np.ndarray
    """(K, 7) candidate poses, goal in the last row, invalid rows repeat the goal."""
    valid: np.ndarray
    """(K,) bool, real candidates (padding rows are False)."""
    clouds: np.ndarray
    """(1 + K, P, 4) float32 clouds in farthest-point order: the start pose, then one per
    candidate (the goal's last)."""
    groups: tuple
    """The Neighbor Embedding's kNN indices of ``clouds``, one (1 + K, S_i, k) int32 per stage."""
    grasp_tcp: np.ndarray
    """(G, 4, 4) the object's grasps in its frame."""
    grasp_width: np.ndarray
    """(G,) widths in [m]."""
    pair_cand: np.ndarray
    """(Q,) candidate row of each grasp pair."""
    pair_g0: np.ndarray
    """(Q,) grasp index of ``g_0``."""
    pair_gi: np.ndarray
    """(Q,) grasp index of ``g_I`` (-1 for the goal candidate: no regrasp)."""
    seg_start: np.ndarray
    """(R, 4, 4) start tcp of each distinct segment."""
    seg_goal: np.ndarray
    """(R, 4, 4) goal tcp of each distinct segment."""
    seg_carrying: np.ndarray
    """(R,) 1.0 where the hand carries the object."""
    pair_segs: np.ndarray
    """(Q, 4) rows of ``seg_*`` making each pair's sequence (-1: unused, the goal's last two)."""
    extents: np.ndarray
    """(3,) object extents in [m] (its own frame)."""

    @property
    def goal_row(self) -> int:
        return len(self.valid) - 1


def _pad_candidates(cands: np.ndarray, k_max: int) -> tuple[np.ndarray, np.ndarray]:
    k = len(cands)
    if k > k_max:
        raise InvalidConfig(f"{k} candidates exceed the padded size {k_max}")
    out = np.repeat(cands[-1:], k_max, axis=0)
    out[: k - 1] = cands[:-1]
    valid = np.zeros(k_max, bool)
    valid[: k - 1] = True
    valid[-1] = True
    return out, valid


def build_entry(
    seed: int,
    split: str = "train",
    m: int = 5,
    n: int = 6,
    max_grasps: int = 6,
    cloud: CloudConfig | None = None,
    n_groups: tuple = (128, 64),
    k_neighbors: int = 16,
    cand_seed: int | None = None,
) -> Entry:
    """Candidates, clouds, grasps and segment poses of problem ``seed`` (host side, CPU).

    ``cand_seed`` seeds the choice of the ``m`` normals (default ``seed``; the solvers use 0).
    """
    prob = pool_problem(seed, split)
    cs = seed if cand_seed is None else cand_seed
    cands, valid = _pad_candidates(
        prob.candidate_poses(m, n, cs),
        m * n + 1,
    )
    pc_ = problem_clouds(prob, cands, cloud or CloudConfig(), seed)
    clouds = np.concatenate([pc_.init[None], pc_.candidates])
    cfg = grasp_config()
    gs = grasplib.AntipodalGraspPlanner(cfg).object_grasps(prob.obj)
    usable = np.asarray(gs.width) <= 0.07

    def mask(pose):
        ok = np.zeros(len(gs.width), bool)
        ok[np.asarray(grasplib.posed_grasps(prob, prob.obj, pose, gs, cfg).index, int)] = True
        return ok & usable

    def top(msk):  # grasps are sorted by quality: the first rows are the best
        return np.flatnonzero(msk)[:max_grasps]

    q0 = prob.robot_q if prob.robot_q is not None else robot.HOME_Q
    t_cur = tcp_pose(Scene(prob), q0)
    t_start, t_goal = pose_to_matrix(prob.start_pose), pose_to_matrix(prob.goal_pose)
    m_start, m_goal = mask(prob.start_pose), mask(prob.goal_pose)
    segs: dict = {}

    def seg(key, a, b, carrying) -> int:
        if key not in segs:
            segs[key] = (len(segs), a, b, carrying)
        return segs[key][0]

    def world(g, t_pose):
        return t_pose @ gs.tcp[g]

    pc, p0, pi, ps = [], [], [], []
    goal_k = len(valid) - 1
    for k in np.flatnonzero(valid):
        t_k = pose_to_matrix(cands[k])
        m_k = m_goal if k == goal_k else mask(cands[k])
        for g0 in top(m_start & m_k):
            s1 = seg(("pick", g0), t_cur, world(g0, t_start), 0.0)
            s2 = seg(("place0", g0, k), world(g0, t_start), world(g0, t_k), 1.0)
            if k == goal_k:
                pc.append(k), p0.append(g0), pi.append(-1), ps.append([s1, s2, -1, -1])
                continue
            for gi in top(m_k & m_goal):
                s3 = seg(("pick-i", g0, k, gi), world(g0, t_k), world(gi, t_k), 0.0)
                s4 = seg(("place-i", k, gi), world(gi, t_k), world(gi, t_goal), 1.0)
                pc.append(k), p0.append(g0), pi.append(gi), ps.append([s1, s2, s3, s4])
    rows = sorted(segs.values())
    eye = np.zeros((0, 4, 4))
    return Entry(
        seed=int(seed),
        split=split,
        candidates=cands,
        valid=valid,
        clouds=clouds,
        groups=group_indices(clouds, n_groups, k_neighbors),
        grasp_tcp=np.asarray(gs.tcp),
        grasp_width=np.asarray(gs.width),
        pair_cand=np.asarray(pc, int),
        pair_g0=np.asarray(p0, int),
        pair_gi=np.asarray(pi, int),
        seg_start=np.asarray([r[1] for r in rows]) if rows else eye,
        seg_goal=np.asarray([r[2] for r in rows]) if rows else eye,
        seg_carrying=np.asarray([r[3] for r in rows], np.float32),
        pair_segs=np.asarray(ps, int).reshape(-1, 4),
        extents=np.asarray(prob.obj.mesh.extents, float),
    )


def build_pool(
    seeds, cache_dir: str | Path, split: str = "train", progress=None, **kwargs
) -> list[Entry]:
    """:func:`build_entry` of every seed, each cached as ``cache_dir/<split>_<seed>.pkl``.

    The cache file name carries the settings (``kwargs``), so a change of ``m``, ``n``, grasps or
    cloud size recomputes instead of reusing stale entries.
    """
    cache = Path(cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    tag = "_".join(
        f"{k}{'-'.join(map(str, v)) if isinstance(v, tuple) else v}"
        for k, v in sorted(kwargs.items())
        if k != "cloud"
    )
    if "cloud" in kwargs:
        c = kwargs["cloud"]
        tag += f"_p{c.n_points}o{c.n_object}w{c.window}"
    out = []
    for s in seeds:
        path = cache / f"{split}_{int(s)}_{tag}.pkl"
        if path.exists():
            entry = pickle.loads(path.read_bytes())
        else:
            entry = build_entry(int(s), split, **kwargs)
            tmp = path.with_suffix(".tmp")
            tmp.write_bytes(pickle.dumps(entry))
            tmp.replace(path)
        out.append(entry)
        if progress is not None:
            progress(1)
    return out


def segment_inputs(entry: Entry, encoding: str) -> np.ndarray:
    """(R, D) PCE inputs of the entry's distinct segments."""
    r = len(entry.seg_carrying)
    ext = np.broadcast_to(entry.extents, (r, 3))
    return encode(entry.seg_start, entry.seg_goal, entry.seg_carrying, ext, encoding)


def best_pairs(entry: Entry, seg_cost: np.ndarray, fail_threshold: float = 15.0):
    """Per candidate, the grasp pair of minimum predicted sequence cost.

    Args:
        entry: the problem.
        seg_cost: (R,) predicted m of each distinct segment.
        fail_threshold: a segment predicted at or above this m counts as failing.

    Returns:
        ``(m_star, success, pair, order)``: (K,) minimum summed m per candidate (``inf`` where it
        has no grasp pair), (K,) bool every segment of that pair below the threshold, (K,) its
        pair index (-1 if none), and (Q,) all pairs sorted by (candidate, predicted cost).
    """
    k = len(entry.valid)
    segc = np.append(np.asarray(seg_cost, float), 0.0)  # row -1 -> 0 cost
    ok_seg = np.append(np.asarray(seg_cost) < fail_threshold, True)
    cost = segc[entry.pair_segs].sum(1)
    ok = ok_seg[entry.pair_segs].all(1)
    m_star = np.full(k, np.inf)
    success = np.zeros(k, bool)
    pair = np.full(k, -1)
    order = np.lexsort((cost, entry.pair_cand))
    for q in order[::-1]:  # last write per candidate is its cheapest
        c = entry.pair_cand[q]
        m_star[c], success[c], pair[c] = cost[q], ok[q], q
    return m_star, success, pair, order


def reward(success, cost, fail_cost: float = 800.0, cost_div: float = 100.0):
    """The paper's episode reward ``5 + success - cost / cost_div``, success 2 or 0.

    ``cost`` is the plan metric ``10 * sum(m)`` on success and ``fail_cost`` otherwise. The paper
    divides by 20 and charges a failure 100; with this project's path cost (0.1 per 0.05 rad
    waypoint) a feasible sequence costs 150-400, so those constants would pay a failure more
    than a success. ``fail_cost`` 800 is a failed four-segment sequence (``10 * 4 * 20``).
    """
    success = np.asarray(success, bool)
    c = np.where(success, np.asarray(cost, float), fail_cost)
    return 5.0 + 2.0 * success - c / cost_div


def pseudo_reward(entry: Entry, seg_cost: np.ndarray, fail_threshold: float = 15.0, **kw):
    """(K,) stage II rewards of every candidate from predicted segment costs (invalid rows: nan)."""
    m_star, success, _, _ = best_pairs(entry, seg_cost, fail_threshold)
    ok = success & np.isfinite(m_star)
    r = reward(ok, 10.0 * np.where(ok, m_star, 0.0), **kw)
    return np.where(entry.valid, r, np.nan)


FAIL_M = FAIL_COST
"""The label cost of a failed segment (20), for reference in thresholds."""
