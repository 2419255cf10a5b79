"""The manipulation sequence of the paper: pick at ``p_0``, (place at ``p_I``, regrasp,) place at ``p_T``.

For a reorientation pose ``p_I`` and grasps ``g_0`` (at the start pose ``p_0``) and ``g_I`` (at
``p_I``), the four segments are, with ``g_i^j = p_j p_i^-1 g_i``:

1. ``g_cur -> g_0``: transit (RRT-Connect/RRT) to the pre-grasp, straight approach, *grasp*;
2. ``g_0 -> g_0^I``: straight lift, transit while holding, straight set-down at ``p_I``, *release*;
3. ``g_0^I -> g_I``: straight retreat, transit to the pre-grasp of ``g_I``, approach, *grasp*;
4. ``g_I -> g_I^T``: lift, transit while holding, set-down at ``p_T``, *release*, retreat.

When ``p_I = p_T`` the direct sequence is segments 1 and 2 (with a final retreat). The cost of a
segment is :func:`mjx_reorient.motion.costs.segment_cost` of its pieces (transit plus the
straight pieces; the label pipeline charges the same function); an IK or planning failure costs :data:`~mjx_reorient.motion.costs.FAIL_COST`. The
plan metric is ``10 * sum(segment costs)`` (the paper's Table II).

:class:`Sequencer` holds one scene's collision checker and caches every segment it has planned by
the grasps and poses it depends on, so a solver that enumerates many ``(p_I, g_0, g_I)`` pays for
each segment once.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import invert, pose_to_matrix
from mjx_reorient.motion.clear_moves import clear_retreat, clear_transit_ends
from mjx_reorient.motion.collision import CollisionChecker
from mjx_reorient.motion.costs import (
    FAIL_COST,
    join_pieces,
    plan_metric,
    resample_path,
    segment_cost,
)
from mjx_reorient.motion.held_clearance import clear_lift, given_pose
from mjx_reorient.motion.ik import IKConfig, solve_ik, tcp_pose
from mjx_reorient.motion.plan import Step
from mjx_reorient.motion.planning import PlannerConfig, plan_path
from mjx_reorient.motion.rest_contact import clutter_clearance
from mjx_reorient.world import robot
from mjx_reorient.world.problem import Problem
from mjx_reorient.world.scene import Scene

__all__ = ["SequenceConfig", "Segment", "SequenceResult", "Sequencer"]


@dataclass(frozen=True)
class SequenceConfig:
    """Settings of the manipulation sequence."""

    approach_distance: float = 0.08
    """Pre-grasp offset in [m], backwards along the tcp's approach (z) axis."""
    lift_height: float = 0.08
    """Height in [m] the object is lifted straight up after a grasp (and lowered before a release)."""
    retreat_distance: float = 0.08
    """Distance in [m] the hand backs off along its approach axis after a release."""
    cartesian_step: float = 0.01
    """Spacing in [m] of the IK waypoints of straight (Cartesian) moves."""
    max_joint_jump: float = 0.25
    """Largest joint-space step in [rad] between IK waypoints of a straight move; a larger one
    means the IK branch flipped and the straight move fails."""
    max_grasp_width: float = 0.07
    """Widest grasp in [m] used: free moves keep the fingers fully open (0.08 m), so this leaves
    5 mm on each side when approaching."""
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    """Settings of the transit planner (OMPL)."""
    ik: IKConfig = field(default_factory=IKConfig)
    """Settings of the IK solver."""
    reach_prior: str = "geometric"
    """Order of the grasp table's IK walk (``PoseFilter.reach_prior``): ``"none"`` quality
    order; ``"geometric"`` (default: first plan 0.91x on novel_dev's reorientation problems,
    BENCHMARKS.md "a reachability prior") / ``"learned"`` (:mod:`~.reach_prior`; not the
    default: it lost to the geometric test in the solver) grasps predicted reachable first.
    Every grasp selected still has collision-free IK."""
    held_clearance: float = 0.003
    """Clearance in [m] the held object keeps from the clutter on the straight lift and
    set-down, once it has risen enough (:mod:`~.held_clearance`: the arm runs a few mm off the
    planned line in physics); pieces tilted away from the nearest item are tried, an
    intermediate placement that cannot keep it is refused. 0: off (exact check only)."""
    reach_fallback: int = 1
    """With a ``reach_prior``: the grasps predicted unreachable are tried (after the others)
    only while fewer than this many are selected (a selection then stops with fewer than
    ``k``, as it does when too few pass IK); a large value makes the prior a pure reordering."""

    def __post_init__(self):
        if self.reach_prior not in ("none", "geometric", "learned"):
            raise InvalidConfig(
                "SequenceConfig.reach_prior must be 'none', 'geometric' or 'learned', "
                f"got {self.reach_prior!r}"
            )
        if int(self.reach_fallback) < 0:
            raise InvalidConfig(
                f"SequenceConfig.reach_fallback must be >= 0, got {self.reach_fallback!r}"
            )
        if not (np.isfinite(self.held_clearance) and self.held_clearance >= 0):
            raise InvalidConfig(
                f"SequenceConfig.held_clearance must be a number >= 0, got {self.held_clearance!r}"
            )
        for name in (
            "approach_distance",
            "lift_height",
            "retreat_distance",
            "cartesian_step",
            "max_joint_jump",
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InvalidConfig(f"SequenceConfig.{name} must be a positive number, got {v!r}")
        if not 0 < self.max_grasp_width <= robot.MAX_OPENING:
            raise InvalidConfig(
                f"SequenceConfig.max_grasp_width must be in (0, {robot.MAX_OPENING}], got {self.max_grasp_width}"
            )


@dataclass
class Segment:
    """One planned segment of a sequence.

    Attributes:
        name: ``"pick"`` (free move ending in a grasp) or ``"place"`` (holding, ending in a release).
        success: whether every IK, straight move and transit succeeded.
        cost: the paper's ``m`` of this segment (``FAIL_COST`` on failure).
        q_end: (7,) final configuration in [rad] (None on failure).
        steps: the plan steps of the segment.
        reason: why it failed ("" on success).
        plan_time: seconds spent planning it.
    """

    name: str
    success: bool
    cost: float
    q_end: np.ndarray | None = None
    steps: list[Step] = field(default_factory=list)
    reason: str = ""
    plan_time: float = 0.0


@dataclass
class SequenceResult:
    """A whole candidate sequence ``(p_I, g_0, g_I)``.

    Attributes:
        success: all segments succeeded.
        cost: the plan metric ``10 * sum(segment costs)``.
        segment_costs: the paper's ``m`` of each segment.
        steps: the plan steps of the whole sequence (empty on failure).
        reorientation_poses: (K, 7) intermediate placements (K = 0 for the direct sequence).
        reason: the first failure.
    """

    success: bool
    cost: float
    segment_costs: list[float]
    steps: list[Step]
    reorientation_poses: np.ndarray
    reason: str = ""


def _translate(t: np.ndarray, local=(0.0, 0.0, 0.0), world=(0.0, 0.0, 0.0)) -> np.ndarray:
    out = t.copy()
    out[:3, 3] = t[:3, 3] + t[:3, :3] @ np.asarray(local) + np.asarray(world)
    return out


def _failed(name: str, reason: str, t0: float) -> Segment:
    return Segment(name, False, FAIL_COST, reason=reason, plan_time=time.perf_counter() - t0)


class Sequencer:
    """Plans manipulation segments in one problem's scene, caching results by their inputs.

    Args:
        problem: the problem.
        config: sequence settings.
        scene: an existing scene of the problem (built if None).
    """

    def __init__(
        self,
        problem: Problem,
        config: SequenceConfig = SequenceConfig(),
        scene: Scene | None = None,
    ):
        self.problem = problem
        self.config = config
        self.scene = scene or Scene(problem)
        self.checker = CollisionChecker(self.scene)
        self.q_start = np.asarray(
            problem.robot_q if problem.robot_q is not None else robot.HOME_Q, dtype=float
        )
        self._cache: dict = {}
        self._ik_cache: dict = {}
        self._straight_cache: dict = {}
        self._near: dict = {}
        self._clear_cache: dict = {}
        self._state: tuple = ()
        self.n_segments_planned = 0
        self.n_transits = 0

    # ------------------------------------------------------------------ states

    def _free(self, object_pose: np.ndarray) -> None:
        self.checker.release(object_pose=object_pose, finger_opening=robot.MAX_OPENING)
        self._state = ("free", np.asarray(object_pose, dtype=float).tobytes())

    def _held(self, t_tcp_obj: np.ndarray, width: float, allow_table: bool) -> None:
        self.checker.set_attached(t_tcp_obj, finger_opening=width, allow_table_contact=allow_table)
        self._state = (
            "held",
            np.asarray(t_tcp_obj, dtype=float).tobytes(),
            float(width),
            allow_table,
        )

    # -------------------------------------------------------------- primitives

    def _ik(self, target: np.ndarray, q_seed: np.ndarray, exact: bool = False):
        """Collision-free IK in the checker's current state, memoised on (target, seed, state);
        ``exact``: free of real penetration only (no padding), for the ends of straight moves,
        which are checked exactly."""
        key = (
            np.asarray(target, dtype=float).tobytes(),
            np.asarray(q_seed, dtype=float).tobytes(),
            self._state,
            exact,
        )
        if key not in self._ik_cache:
            valid = self.checker.is_valid
            if exact:
                valid = partial(self.checker.is_valid, exact=True)
            self._ik_cache[key] = solve_ik(
                self.scene, target, q_seed, self.config.ik, validity_fn=valid
            )
        return self._ik_cache[key]

    def _inside_padding(self, object_pose: np.ndarray) -> bool:
        """Whether the object resting at ``object_pose`` is closer to a clutter item than the
        checker's padding (then no padded placement there exists); memoised per pose."""
        key = np.asarray(object_pose, dtype=float).tobytes()
        if key not in self._near:
            dist, _ = clutter_clearance(self.checker, object_pose, 2.0 * self.checker.padding)
            self._near[key] = dist < self.checker.padding
        return self._near[key]

    def reachable(self, object_pose: np.ndarray, t_grasp: np.ndarray) -> bool:
        """Whether the grasp ``t_grasp`` (4, 4) of the object resting at ``object_pose`` has a
        collision-free IK solution (the one :meth:`pick` uses)."""
        self._free(object_pose)
        return self._ik(t_grasp, self.q_start).success

    def _straight(self, q_from: np.ndarray, t_to: np.ndarray) -> np.ndarray | None:
        """Joint path (N, 7) that moves the tcp on a straight line from ``q_from``'s pose to ``t_to``.

        Waypoints every ``cartesian_step`` are solved by IK, each seeded by the previous; the path
        is then collision-checked densely in the checker's current state. None on failure.
        Memoised on (``q_from``, ``t_to``, state), so :meth:`screen` and the segments share it.
        """
        key = (
            np.asarray(q_from, dtype=float).tobytes(),
            np.asarray(t_to, dtype=float).tobytes(),
            self._state,
        )
        if key not in self._straight_cache:
            self._straight_cache[key] = self._straight_path(q_from, t_to)
        out = self._straight_cache[key]
        return None if out is None else out.copy()

    def _straight_path(self, q_from: np.ndarray, t_to: np.ndarray) -> np.ndarray | None:
        cfg = self.config
        t_from = tcp_pose(self.scene, q_from)
        dist = float(np.linalg.norm(t_to[:3, 3] - t_from[:3, 3]))
        n = max(1, int(np.ceil(dist / cfg.cartesian_step)))
        ik_cfg = replace(cfg.ik, n_seeds=0)
        path = [q_from]
        for k in range(1, n + 1):
            target = t_from.copy()
            target[:3, 3] = t_from[:3, 3] + (t_to[:3, 3] - t_from[:3, 3]) * (k / n)
            target[:3, :3] = t_to[:3, :3] if k == n else t_from[:3, :3]
            res = solve_ik(self.scene, target, path[-1], ik_cfg)
            if not res.success or np.linalg.norm(res.q - path[-1]) > cfg.max_joint_jump:
                return None
            path.append(res.q)
        path = resample_path(np.asarray(path))
        return path if self.checker.check_path(path) else None

    def _transit(self, q_a: np.ndarray, q_b: np.ndarray, key) -> np.ndarray | None:
        seed = zlib.crc32(repr(key).encode()) ^ self.config.planner.seed
        cfg = replace(self.config.planner, seed=seed)
        self.n_transits += 1
        res = plan_path(self.checker, q_a, q_b, cfg)
        return resample_path(res.path) if res.success else None

    # ---------------------------------------------------------------- segments

    def _pick_ends(self, q_from, object_pose, t_grasp, retreat: bool):
        """The pieces of :meth:`pick` other than its transit: ``(back, up, reason)``, ``back``
        the retreat (None without one), ``up`` the approach reversed (from the grasp out to the
        pre-grasp), ``reason`` the first failure ("" when both exist)."""
        cfg = self.config
        self._free(object_pose)
        back = None
        if retreat:
            t_back = _translate(tcp_pose(self.scene, q_from), local=(0, 0, -cfg.retreat_distance))
            back = self._straight(q_from, t_back)
            back = clear_retreat(self, q_from) if back is None else back  # up, if blocked
            if back is None:
                return None, None, "retreat after release failed"
        # Seeded from the start configuration, so a grasp's configuration depends on the grasp
        # alone and later segments can be cached by grasp.
        ik = self._ik(t_grasp, self.q_start)
        if not ik.success:
            return back, None, "no collision-free IK solution for the grasp"
        up = self._straight(ik.q, _translate(t_grasp, local=(0, 0, -cfg.approach_distance)))
        if up is None:
            return back, None, "straight approach to the grasp is blocked"
        return back, up, ""

    def pick(
        self, key, q_from: np.ndarray, object_pose: np.ndarray, t_grasp: np.ndarray, retreat: bool
    ) -> Segment:
        """Free segment: (retreat from the released object,) transit, approach, grasp.

        Args:
            key: cache key identifying the segment's inputs.
            q_from: (7,) configuration the segment starts at.
            object_pose: (7,) where the object rests.
            t_grasp: (4, 4) world tcp transform of the grasp.
            retreat: whether to back off first (``q_from`` is at a release).
        """
        if key in self._cache:
            return self._cache[key]
        t0 = time.perf_counter()
        back, up, why = self._pick_ends(q_from, object_pose, t_grasp, retreat)
        if retreat and back is None:
            seg = _failed("pick", why, t0)
            self._cache[key] = seg
            return seg
        pieces = [] if back is None else [back]
        q_cur = q_from if back is None else back[-1]
        if why:
            seg = _failed("pick", why, t0)
        else:
            transit = self._transit(q_cur, up[-1], ("transit-free", key))
            if transit is None:
                seg = _failed("pick", "transit to the pre-grasp failed", t0)
            else:
                pieces += [transit, up[::-1]]
                path = join_pieces(pieces)
                seg = Segment(
                    "pick",
                    True,
                    segment_cost(pieces),
                    path[-1],
                    [Step.move(path, holding=False)],
                    "",
                    time.perf_counter() - t0,
                )
        self.n_segments_planned += 1
        self._cache[key] = seg
        return seg

    def _place_ends(self, q_grasp, object_pose, t_grasp, width, target_pose, final_retreat):
        """The pieces of :meth:`place` other than its transit: ``(lift, down_rev, back,
        reason)``, ``down_rev`` the set-down reversed (from the placement up), ``back`` the final
        retreat (None without one), ``reason`` the first failure ("" when all exist)."""
        cfg = self.config
        t_tcp_obj = invert(t_grasp) @ pose_to_matrix(object_pose)
        t_place = pose_to_matrix(target_pose) @ invert(t_tcp_obj)
        self._held(t_tcp_obj, width, allow_table=True)
        lift = clear_lift(self, q_grasp, t_grasp, given_pose(self.problem, object_pose))
        if lift is None:
            return None, None, None, "straight lift is blocked"
        ik = self._ik(t_place, lift[-1])
        if not ik.success and self._inside_padding(target_pose):
            # The placement is the bottom of the straight set-down, which is checked exactly (no
            # padding); its top, the transit's end, keeps the padding. A target pose closer to
            # clutter than the padding (a problem's goal 1.2 mm from a box) is reachable so.
            ik = self._ik(t_place, lift[-1], exact=True)
        if not ik.success:
            return lift, None, None, "no collision-free IK solution for the placement"
        down_rev = clear_lift(self, ik.q, t_place, given_pose(self.problem, target_pose))
        if down_rev is None:
            return lift, None, None, "straight set-down is blocked"
        back = None
        if final_retreat:
            # from where the set-down ends, the placement's configuration (down_rev[0])
            self._free(target_pose)
            back = self._straight(
                down_rev[0], _translate(t_place, local=(0, 0, -cfg.retreat_distance))
            )
            back = clear_retreat(self, down_rev[0]) if back is None else back
            if back is None:
                return lift, down_rev, None, "retreat after the final release failed"
        return lift, down_rev, back, ""

    def place(
        self,
        key,
        q_grasp: np.ndarray,
        object_pose: np.ndarray,
        t_grasp: np.ndarray,
        width: float,
        target_pose: np.ndarray,
        final_retreat: bool,
    ) -> Segment:
        """Holding segment: lift, transit, set down at ``target_pose``, release (, retreat).

        Args:
            key: cache key identifying the segment's inputs.
            q_grasp: (7,) grasp configuration the segment starts at.
            object_pose: (7,) where the object rests when grasped.
            t_grasp: (4, 4) world tcp transform of the grasp at ``object_pose``.
            width: grasp width in [m].
            target_pose: (7,) where the object is set down.
            final_retreat: append the retreat after the release (last segment).
        """
        if key in self._cache:
            return self._cache[key]
        t0 = time.perf_counter()
        lift, down_rev, back, why = self._place_ends(
            q_grasp, object_pose, t_grasp, width, target_pose, final_retreat
        )
        if why:
            seg = _failed("place", why, t0)
        else:
            t_tcp_obj = invert(t_grasp) @ pose_to_matrix(object_pose)
            self._held(t_tcp_obj, width, allow_table=False)
            t_place = pose_to_matrix(target_pose) @ invert(t_tcp_obj)  # tops inside the padding:
            lift, down_rev = clear_transit_ends(self, q_grasp, t_grasp, lift, t_place, down_rev)
            transit = self._transit(lift[-1], down_rev[-1], ("transit-held", key))
            if transit is None:
                seg = _failed("place", "transit while holding failed", t0)
            else:
                pieces = [lift, transit, down_rev[::-1]]
                path = join_pieces(pieces)
                steps = [Step.move(path, holding=True), Step.release()]
                q_end = path[-1]
                if back is not None:
                    steps.append(Step.move(back, holding=False))
                    pieces.append(back)
                    q_end = back[-1]
                seg = Segment(
                    "place", True, segment_cost(pieces), q_end, steps, "", time.perf_counter() - t0
                )
        self.n_segments_planned += 1
        self._cache[key] = seg
        return seg

    def screen(self, poses, t_grasps, widths) -> tuple[int, str] | None:
        """Every piece of a chain's segments except the transits, in the order the segments
        plan them: the exact pre-filter of a sequence, before any transit is planned.

        The pieces are the segments' own (:meth:`_pick_ends`, :meth:`_place_ends`, memoised IK
        and straight moves in the same checker states), so a chain that fails here fails when
        planned, at the same segment, and one that passes plans with them without solving them
        again.

        Args:
            poses: the object poses ``P_0 .. P_{d+1}`` (start, intermediate poses, goal), (7,)
                each.
            t_grasps: (4, 4) world tcp transform of grasp ``j`` at ``P_j``, for ``j <= d``.
            widths: width [m] of grasp ``j``.

        Returns:
            None when every piece exists, else ``(segment index, reason)`` of the first failure
            (segments numbered as planned: pick 0, place 1, pick 2, ...).
        """
        q = self.q_start
        n = len(poses) - 1
        for j in range(n):
            _, up, why = self._pick_ends(q, poses[j], t_grasps[j], retreat=j > 0)
            if why:
                return 2 * j, why
            _, down_rev, _, why = self._place_ends(
                up[0], poses[j], t_grasps[j], widths[j], poses[j + 1], final_retreat=j == n - 1
            )
            if why:
                return 2 * j + 1, why
            q = down_rev[0]
        return None

    # -------------------------------------------------------------- sequences

    def sequence(
        self,
        p_i: np.ndarray | None,
        i_pose: int,
        g0: int,
        t_g0: np.ndarray,
        w0: float,
        g_i: int | None = None,
        t_gi: np.ndarray | None = None,
        wi: float | None = None,
    ) -> SequenceResult:
        """Plan a whole sequence; ``p_i = None`` means the direct sequence (``p_I = p_T``).

        Args:
            p_i: (7,) reorientation pose, or None for the direct sequence.
            i_pose: index of ``p_i`` in the candidate set (a cache key).
            g0: index of ``g_0`` in the object's grasp set (a cache key).
            t_g0: (4, 4) world tcp transform of ``g_0`` at the start pose.
            w0: width of ``g_0`` in [m].
            g_i, t_gi, wi: the same for ``g_I`` at ``p_i`` (ignored for the direct sequence).
        """
        prob = self.problem
        p0, pt = prob.start_pose, prob.goal_pose
        segs = []
        s1 = self.pick(("pick", g0), self.q_start, p0, t_g0, retreat=False)
        segs.append(s1)
        if s1.success:
            target = pt if p_i is None else p_i
            s2 = self.place(
                ("place0", g0, i_pose), s1.q_end, p0, t_g0, w0, target, final_retreat=p_i is None
            )
            segs.append(s2)
            if s2.success and p_i is not None:
                s3 = self.pick(("pick-i", g0, i_pose, g_i), s2.q_end, p_i, t_gi, retreat=True)
                segs.append(s3)
                if s3.success:
                    s4 = self.place(
                        ("place-i", i_pose, g_i), s3.q_end, p_i, t_gi, wi, pt, final_retreat=True
                    )
                    segs.append(s4)
        n_needed = 2 if p_i is None else 4
        costs = [s.cost for s in segs] + [FAIL_COST] * (n_needed - len(segs))
        ok = len(segs) == n_needed and all(s.success for s in segs)
        steps: list[Step] = []
        if ok:
            widths = [w0] if p_i is None else [w0, wi]
            for k, s in enumerate(segs):
                steps += s.steps
                if s.name == "pick":
                    steps.append(Step.grasp(widths[k // 2]))
        reason = next((s.reason for s in segs if not s.success), "")
        rp = np.zeros((0, 7)) if p_i is None else np.asarray(p_i, dtype=float)[None]
        return SequenceResult(ok, plan_metric(costs), costs, steps, rp, reason)
