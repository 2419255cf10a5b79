"""The grasp table: the object's grasps and, per object pose, which of them are usable there.

One table per problem, shared by every solver (ES, the anytime solver, ESCE, the chain book):
it holds the masks of the poses seen so far and selects the grasps a pair of poses shares
(free hand at both, collision-free IK at each), the selection every solver plans with.
"""

from __future__ import annotations

import time

import numpy as np

from mjx_reorient.geometry import pose_to_matrix
from mjx_reorient.motion import grasp_hold, grasp_seat
from mjx_reorient.motion import grasps as grasplib
from mjx_reorient.motion.grasp_filter import PoseFilter
from mjx_reorient.motion.prefilter import hand_masks
from mjx_reorient.motion.sequence import Sequencer

__all__ = ["GraspTable", "default_grasp_config"]


def default_grasp_config(padding: float, sequence, **overrides) -> grasplib.GraspConfig:
    """The grasp settings a table uses without a ``config``: a hand margin 1 mm above the
    planner's collision ``padding`` [m], the longest straight move at a grasp of ``sequence``
    (a :class:`~.sequence.SequenceConfig`) as the approach that must be free, ``overrides``."""
    base = dict(
        hand_margin=padding + 0.001,
        pregrasp_distance=max(sequence.approach_distance, sequence.retreat_distance),
    )
    base.update(overrides)
    return grasplib.GraspConfig(**base)


class GraspTable:
    """The object's grasps and, per object pose, which of them are usable there.

    Collision filtering and reachability are :class:`~mjx_reorient.motion.grasp_filter.PoseFilter`
    (every grasp of the object, filtered at the pose, batched collision-free IK in the
    sequencer's scene and padding, no cap before the filters).

    Args:
        sequencer: provides the scene and the IK.
        max_width: widest usable grasp in [m].
        config: grasp settings; default: :class:`GraspConfig` with a hand margin 1 mm above
            the planner's collision padding and the sequence's approach / retreat distance.
        batched: hand masks by :func:`~mjx_reorient.motion.prefilter.hand_masks` (the same
            masks, several poses in one pass, see :meth:`prefetch`); False: one pose at a time
            by ``PoseFilter.free`` (the path before issue 16).
    """

    def __init__(
        self,
        sequencer: Sequencer,
        max_width: float,
        config: grasplib.GraspConfig | None = None,
        batched: bool = True,
    ):
        self.sequencer = sequencer
        problem = sequencer.problem
        # The hand filter's margin exceeds the planner's collision padding, so a grasp it keeps
        # is not rejected again by the padded IK validity check.
        # The approach that must be free is the sequence's longest straight move at a grasp.
        self.config = config or self.default_config(sequencer)
        self.filter = PoseFilter(
            problem,
            config=self.config,
            scene=sequencer.scene,
            ik=sequencer.config.ik,
            padding=sequencer.checker.padding,
        )
        self.grasps = self.filter.grasps
        self.usable = np.asarray(self.grasps.width) <= max_width
        self.batched = bool(batched)
        self.filter.batched = self.batched
        self.filter.reach_prior = sequencer.config.reach_prior
        self.filter.reach_fallback = int(sequencer.config.reach_fallback)
        self._masks: dict = {}
        # Seated grasps (grasp_seat: the closing line crosses the faces square) are planned
        # with first; ``top`` falls back to the others where none is shared and reachable.
        self.seated = grasp_seat.seated(
            self.filter.obj.mesh, self.grasps.contacts, self.config.max_seat_tilt
        )
        # The hold (grasp_hold): the grasps' own factor, and the gravity lever's arms and scale
        # for the per-carry torque factor of ``top``.
        self.hold_weight = float(self.config.hold_weight)
        if self.hold_weight > 0 and len(self.grasps):
            obj = self.filter.obj
            held = self.grasps.hold
            self._hold = np.ones(len(self.grasps)) if held is None else np.asarray(held, float)
            self._arms = grasp_hold.torque_arms(obj, self.grasps.tcp, self.grasps.contacts)
            self._lever = grasp_hold.lever_scale(obj, self.config)

    @staticmethod
    def default_config(sequencer: Sequencer, **overrides) -> grasplib.GraspConfig:
        """The grasp settings of a table built without ``config``
        (:func:`default_grasp_config` for the sequencer's padding and sequence)."""
        return default_grasp_config(sequencer.checker.padding, sequencer.config, **overrides)

    def hold(self, poses) -> np.ndarray:
        """(G,) the hold factor of every grasp for a carry through object ``poses`` (7,) each
        (:mod:`~mjx_reorient.motion.grasp_hold`: the grasp's friction margin and contact patch
        times the worst gravity-torque factor at the poses and between them) over
        ``config.hold_enough``, at most 1, raised to ``config.hold_weight``; ones when that
        is 0."""
        if self.hold_weight <= 0 or len(self.grasps) == 0:
            return np.ones(len(self.grasps))
        quats = np.asarray([np.asarray(p, dtype=float)[3:7] for p in poses])
        gravity = grasp_hold.carry_gravity(quats)
        h = self._hold * grasp_hold.torque_factor(self._arms, self._lever, gravity)
        h = np.minimum(h / self.config.hold_enough, 1.0)
        return h if self.hold_weight == 1.0 else h**self.hold_weight

    def mask(self, key, pose: np.ndarray) -> np.ndarray:
        """(G,) bool: grasps whose hand is collision-free with the object at ``pose``."""
        return self._entry(key, pose)[0]

    def prefetch(self, items) -> None:
        """Compute the masks of every ``(key, pose)`` of ``items`` not known yet, together
        (one :func:`~mjx_reorient.motion.prefilter.hand_masks` pass; one pose at a time when
        not ``batched``)."""
        todo = [(key, pose) for key, pose in items if key not in self._masks]
        if not todo:
            return
        if self.batched:
            res = hand_masks(self.filter, [pose for _, pose in todo])
        else:
            res = [self.filter.free(pose) for _, pose in todo]
        for (key, pose), (m, q) in zip(todo, res, strict=True):
            self._masks[key] = (m & self.usable, q, np.asarray(pose, dtype=float))

    def _entry(self, key, pose):
        if key not in self._masks:
            self.prefetch([(key, pose)])
        return self._masks[key]

    def top(self, keys, k: int, deadline: float | None = None) -> tuple[list[int], str | None]:
        """The ``k`` best grasps free at every pose of ``keys`` (mask keys, poses registered by
        :meth:`mask`) and reachable by collision-free IK at each; ranked by the product of the
        per-pose qualities, times the hold of a carry between the poses (:meth:`hold`; off with
        ``config.hold_weight = 0``); mutually apart (the filter's NMS); of those, the ones whose
        hold is below ``config.hold_keep`` times the best one's are left out. Only seated grasps
        (:attr:`seated`, :mod:`~.grasp_seat`) are selected where any of them is shared and
        reachable; the others otherwise.

        Returns:
            The grasp rows, and None or the failure kind when the list is empty
            (``"no_shared_grasp"``, ``"ik_unreachable"``, or ``"out_of_time"`` when
            ``deadline`` passed first).
        """
        entries = [self._masks[key] for key in keys]
        mask = np.logical_and.reduce([e[0] for e in entries])
        if not mask.any():
            return [], "no_shared_grasp"
        base = np.maximum(np.asarray(self.grasps.quality), 1e-12)
        rank = base * np.prod([e[1] / base for e in entries], axis=0)
        poses = [e[2] for e in entries]
        hold = None
        if self.hold_weight > 0:
            hold = self.hold(poses)
            rank = rank * hold

        # Reachability by the filter's batched IK (from robot_q first, then restarts): far
        # cheaper per grasp than one-by-one solves; the pick solves its own IK again.
        rows = np.zeros(0, dtype=int)
        seated = mask & self.seated
        if seated.any():
            rows = self.filter.select(
                poses[0], seated, rank, k, poses=tuple(poses[1:]), deadline=deadline
            )
        late = deadline is not None and time.perf_counter() > deadline
        if rows.size == 0 and not late and not np.array_equal(seated, mask):
            # no seated grasp shared and reachable: the others (they turn in the hand a little)
            rows = self.filter.select(
                poses[0], mask, rank, k, poses=tuple(poses[1:]), deadline=deadline
            )
        if rows.size == 0:
            late = deadline is not None and time.perf_counter() > deadline
            return [], "out_of_time" if late else "ik_unreachable"
        if hold is not None and self.config.hold_keep > 0:
            # the solvers plan with every row (the anytime solver keeps the cheapest plan, by
            # whichever grasp): grasps that hold far worse than the best selected are not given
            rows = rows[hold[rows] >= self.config.hold_keep * hold[rows].max()]
        return [int(g) for g in rows], None

    def world(self, g: int, pose: np.ndarray) -> np.ndarray:
        """(4, 4) world tcp transform of grasp ``g`` with the object at ``pose``."""
        return pose_to_matrix(pose) @ np.asarray(self.grasps.tcp[g])

    def width(self, g: int) -> float:
        return float(self.grasps.width[g])
