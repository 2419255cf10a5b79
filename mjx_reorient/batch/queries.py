"""Solver-domain label queries: the segments the sequencer plans, in random cluttered scenes.

A scene is ``sample_problem(seed, object_name=...)`` with a library object drawn (by the scene
seed) from an object list. Its *object poses* are the problem's start pose followed by the
reorientation candidate set (``candidate_poses``: ``m`` stable normals x ``n`` yaws at the
start's xy, then the goal pose), i.e. every pose ES ever holds or sets the object at. Each pose
has its *usable grasps*, the ones a solver would price there: the object's grasps filtered at
the pose by ES's :class:`~mjx_reorient.motion.grasp_filter.PoseFilter` (hand free of the table,
the clutter and the object along the approach, no wider than ``SequenceConfig.max_grasp_width``)
and kept only where collision-free IK exists, the best ``per_pose`` of each pose and the best
``per_pair`` of each pose pair of ES's sequences (reachable at both ends), as ES's
``GraspTable.top`` selects them. Grasps the solver never uses (no IK at their pose) are not
labelled: their failures would teach the PCE a cost no solver ever asks for.

A query is one segment of :class:`~mjx_reorient.motion.sequence.Sequencer`:

* ``FREE_HOME`` (segment 1): from the home configuration, transit to the pre-grasp of grasp
  ``grasp_b`` at pose ``pose_b``, approach, grasp (``Sequencer.pick(retreat=False)``);
* ``FREE_REGRASP`` (segment 3): the hand has just released grasp ``grasp_a`` at pose ``pose_b``
  (``pose_a == pose_b``); retreat, transit, approach grasp ``grasp_b`` at the same pose
  (``Sequencer.pick(retreat=True)``);
* ``CARRY`` (segments 2 and 4): grasp ``grasp_a`` at ``pose_a``; lift, transit holding the object,
  set down at ``pose_b != pose_a``, release; with the final retreat when ``pose_b`` is the goal
  (``final_retreat``, as the sequencer does for the last segment) (``Sequencer.place``).

Scenes whose object has no usable grasp anywhere are never drawn. The mix is ``kind_weights``; poses are uniform over the pose set (the goal only as a carry target),
grasps uniform over the usable ones (for a carry: usable at both ends). Query ``i`` depends only on
``(seed, i)`` (``default_rng([seed, i])``) and the scene set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import invert, pose_to_matrix

__all__ = ["FREE_HOME", "FREE_REGRASP", "CARRY", "KINDS", "SceneSet", "Queries", "sample_queries"]

FREE_HOME, FREE_REGRASP, CARRY = 0, 1, 2
KINDS = ("free_home", "free_regrasp", "carry")
"""Names of the query kinds (the values of ``Queries.kind``)."""


@dataclass
class _SceneInfo:
    problem: object
    poses: np.ndarray  # (P, 7), row 0 the start pose, the last row the goal
    grasps_obj: np.ndarray  # (G, 4, 4) object-frame tcp of the object's grasps
    widths: np.ndarray  # (G,)
    usable: np.ndarray  # (P, G) bool
    extents: np.ndarray  # (3,)
    object_name: str


class SceneSet:
    """The scenes of a run, their object poses and usable grasps (host side, built once).

    Args:
        scene_seeds: ``sample_problem`` seeds.
        objects: library names the scene's object is drawn from (by ``default_rng(seed)``).
        n_clutter: clutter items per scene.
        m, n: the candidate set's normals and yaws (the solver's defaults: 5 x 6).
        max_grasp_width: widest usable grasp [m].
        hand_margin: the grasp filter's hand padding [m] (ES: the checker's padding + 1 mm).
        pregrasp_distance: the straight approach [m] the hand must be free along (ES's).
        per_pose: grasps kept per pose: the best by quality with collision-free IK there.
        per_pair: grasps kept per pose pair of ES's sequences (start-candidate, candidate-goal):
            the best free at both poses and reachable at both (``SolverConfig.max_grasps``).
    """

    def __init__(
        self,
        scene_seeds,
        objects,
        n_clutter: int = 5,
        m: int = 5,
        n: int = 6,
        max_grasp_width: float = 0.07,
        hand_margin: float = 0.005,
        pregrasp_distance: float = 0.08,
        per_pose: int = 12,
        per_pair: int = 6,
    ):
        from mjx_reorient.motion import grasps as grasplib
        from mjx_reorient.motion.grasp_filter import PoseFilter
        from mjx_reorient.world.problem import SampleConfig, sample_problem

        objects = list(objects)
        if not objects:
            raise InvalidConfig("objects: the object list is empty")
        if per_pose < 1 or per_pair < 1:
            raise InvalidConfig(f"per_pose and per_pair must be >= 1, got {per_pose}, {per_pair}")
        # ES's grasp settings (motion.grasp_table.GraspTable): the hand must be free along the
        # sequence's longest straight move at a grasp.
        gcfg = grasplib.GraspConfig(hand_margin=hand_margin, pregrasp_distance=pregrasp_distance)
        self.scenes: list[_SceneInfo] = []
        for s in scene_seeds:
            name = objects[int(np.random.default_rng([int(s), 7]).integers(len(objects)))]
            prob = sample_problem(int(s), SampleConfig(n_clutter=n_clutter), object_name=name)
            cands = prob.candidate_poses(m, n, seed=int(s))
            poses = np.concatenate([np.asarray(prob.start_pose, float)[None], cands])
            pf = PoseFilter(prob, config=gcfg)
            gs = pf.grasps
            narrow = np.asarray(gs.width) <= max_grasp_width
            free = [pf.free(p) for p in poses]
            usable = np.zeros((len(poses), len(gs)), bool)
            # The grasps a solver prices: per pose the best reachable ones (free hand and
            # collision-free IK there), and per pose pair of ES's sequences (start-candidate,
            # candidate-goal) the best reachable at both ends, ranked as ES ranks them.
            for k, p in enumerate(poses):
                mask, quality = free[k]
                usable[k, pf.select(p, mask & narrow, quality, per_pose)] = True
            goal = len(poses) - 1
            pairs = [(0, c) for c in range(1, goal + 1)] + [(c, goal) for c in range(1, goal)]
            base = np.maximum(np.asarray(gs.quality), 1e-12)
            for a, b in pairs:
                mask = free[a][0] & free[b][0] & narrow
                if not mask.any():
                    continue
                rank = base * (free[a][1] / base) * (free[b][1] / base)
                rows = pf.select(poses[a], mask, rank, per_pair, poses=(poses[b],))
                usable[a, rows] = True
                usable[b, rows] = True
            self.scenes.append(
                _SceneInfo(
                    prob,
                    poses,
                    np.asarray(gs.tcp, float),
                    np.asarray(gs.width, float),
                    usable,
                    np.asarray(prob.obj.extents, float),
                    name,
                )
            )

    def __len__(self) -> int:
        return len(self.scenes)

    def grasp_tcp(self, sid: int, pose: int, grasp: int) -> np.ndarray:
        """(4, 4) world tcp of grasp ``grasp`` with the object at pose ``pose`` of scene ``sid``."""
        sc = self.scenes[sid]
        return pose_to_matrix(sc.poses[pose]) @ sc.grasps_obj[grasp]

    def describe(self) -> list[dict]:
        return [
            {
                "object": sc.object_name,
                "n_poses": int(len(sc.poses)),
                "n_grasps": int(len(sc.widths)),
                "usable_per_pose": [int(u) for u in sc.usable.sum(1)],
                "extents": [float(e) for e in sc.extents],
                "table_height": float(sc.problem.table.height),
                "n_clutter": len(sc.problem.clutter),
            }
            for sc in self.scenes
        ]


@dataclass
class Queries:
    """N segment queries (see the module docstring); arrays of shape (N,) unless noted.

    Attributes:
        index: global sample index.
        scene_id: scene of the query (row of the :class:`SceneSet`).
        kind: ``FREE_HOME``, ``FREE_REGRASP`` or ``CARRY``; -1 where the scene has no usable grasp.
        pose_a, grasp_a: where the hand starts (the released or picked grasp; -1 for FREE_HOME).
        pose_b, grasp_b: the pose of the grasp to take (free) or the set-down pose (carry;
            ``grasp_b`` -1).
        final_retreat: the carry ends with the retreat (its target is the goal pose).
        width: the grasp width in [m] of the held grasp (carry) or the grasp to take (free).
        start_tcp, goal_tcp: (N, 4, 4) the segment's start and end tcp transforms (home tcp, the
            released grasp, or the picked grasp; the grasp to take or the set-down tcp).
        extents: (N, 3) object extents [m].
    """

    index: np.ndarray
    scene_id: np.ndarray
    kind: np.ndarray
    pose_a: np.ndarray
    grasp_a: np.ndarray
    pose_b: np.ndarray
    grasp_b: np.ndarray
    final_retreat: np.ndarray
    width: np.ndarray
    start_tcp: np.ndarray
    goal_tcp: np.ndarray
    extents: np.ndarray

    @property
    def carrying(self) -> np.ndarray:
        return self.kind == CARRY

    def __len__(self) -> int:
        return len(self.index)


def _sample_one(rng, sc: _SceneInfo, kind_weights) -> tuple:
    n_pose = len(sc.poses)
    goal = n_pose - 1
    w = np.asarray(kind_weights, float) / np.sum(kind_weights)
    kind = int(rng.choice(3, p=w))
    if kind == CARRY:
        for _ in range(20):
            pa = int(rng.integers(goal))  # start or a candidate
            pb = int(rng.integers(n_pose - 1))
            pb = pb + (pb >= pa)  # any other pose, the goal included
            both = np.flatnonzero(sc.usable[pa] & sc.usable[pb])
            if len(both):
                return kind, pa, int(rng.choice(both)), pb, -1, pb == goal
        kind = FREE_HOME
    for _ in range(20):
        pb = int(rng.integers(goal))
        ok = np.flatnonzero(sc.usable[pb])
        if kind == FREE_REGRASP and len(ok) >= 2:
            ga, gb = rng.choice(ok, size=2, replace=False)
            return kind, pb, int(ga), pb, int(gb), False
        if kind == FREE_HOME and len(ok):
            return kind, -1, -1, pb, int(rng.choice(ok)), False
    return -1, -1, -1, -1, -1, False


def sample_queries(
    scenes: SceneSet, seed: int, indices: np.ndarray, kind_weights=(1.0, 1.0, 2.0)
) -> Queries:
    """The queries of global sample ``indices`` (pure in ``(seed, i)`` and the scene set).

    Args:
        scenes: the run's scenes.
        seed: the run's seed.
        indices: (N,) global sample indices.
        kind_weights: relative frequency of FREE_HOME, FREE_REGRASP, CARRY (ES plans one of each
            free kind per two carries: segments 1, 3 and 2, 4).
    """
    from mjx_reorient.world import robot

    indices = np.asarray(indices, np.int64)
    n = len(indices)
    cols = np.full((n, 6), -1, np.int64)
    sid = np.zeros(n, np.int32)
    live = np.flatnonzero([sc.usable.any() for sc in scenes.scenes])
    if len(live) == 0:
        raise InvalidConfig("no scene of the run has a usable grasp; use other --scene-seeds")
    for j, i in enumerate(indices):
        rng = np.random.default_rng([int(seed), int(i)])
        sid[j] = int(live[rng.integers(len(live))])
        cols[j] = _sample_one(rng, scenes.scenes[sid[j]], kind_weights)
    kind, pa, ga, pb, gb, fr = cols.T
    start = np.tile(np.eye(4), (n, 1, 1))
    goal = np.tile(np.eye(4), (n, 1, 1))
    width = np.full(n, robot.MAX_OPENING)
    ext = np.zeros((n, 3))
    t_home = robot.dh_forward_kinematics(robot.HOME_Q, "tcp")  # base at the world origin
    for j in range(n):
        sc = scenes.scenes[sid[j]]
        ext[j] = sc.extents
        k = kind[j]
        if k == FREE_HOME:
            start[j] = t_home
        elif k >= 0:
            start[j] = scenes.grasp_tcp(sid[j], pa[j], ga[j])
        if k in (FREE_HOME, FREE_REGRASP):
            goal[j] = scenes.grasp_tcp(sid[j], pb[j], gb[j])
            width[j] = sc.widths[gb[j]]
        elif k == CARRY:
            # The object keeps its pose in the hand: t_place = T(p_b) T(p_a)^-1 t_grasp.
            ta, tb = pose_to_matrix(sc.poses[pa[j]]), pose_to_matrix(sc.poses[pb[j]])
            goal[j] = tb @ invert(ta) @ start[j]
            width[j] = sc.widths[ga[j]]
        else:
            goal[j] = t_home
    return Queries(
        index=indices,
        scene_id=sid,
        kind=kind.astype(np.int8),
        pose_a=pa.astype(np.int32),
        grasp_a=ga.astype(np.int32),
        pose_b=pb.astype(np.int32),
        grasp_b=gb.astype(np.int32),
        final_retreat=fr.astype(bool),
        width=width,
        start_tcp=start,
        goal_tcp=goal,
        extents=ext,
    )
