"""Joint-space motion planning for the Panda arm with OMPL, checked by MuJoCo C.

:func:`plan_path` answers one query ``q_start -> q_goal`` in the scene of a
:class:`~mjx_reorient.motion.collision.CollisionChecker` (whatever it holds at the moment: free fingers or
an attached object). The steps are:

1. start and goal are checked first (OMPL would spend its whole time limit on a goal in collision);
2. the straight line is tried, checked densely (far end first, then midpoints, so a blocked line
   costs few checks); a free line is the answer and needs no further check;
3. otherwise OMPL RRT-Connect or RRT searches a 7-D ``RealVectorStateSpace`` bounded by the joint
   limits, with the MuJoCo checker as validity checker and a motion validator that checks every
   ``resolution`` [rad] (L2 in joint space);
4. the path is shortcut with OMPL's ``PathSimplifier`` (a bounded number of vertex-reduction and
   partial-shortcut rounds, so the result is repeatable for a seed);
5. the path is checked densely at ``dense_check_resolution``; if that fails, the query is planned
   again with half the resolution (up to ``max_repairs`` times) and a colliding path is never
   returned.

The returned path is resampled at :data:`mjx_reorient.motion.costs.RESAMPLE_STEP` and its cost is
:func:`mjx_reorient.motion.costs.path_cost` (``0.1 * path_len``; :data:`~mjx_reorient.motion.costs.FAIL_COST` on
failure).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion import costs
from mjx_reorient.motion.collision import DENSE_RESOLUTION, CollisionChecker

__all__ = [
    "PLANNERS",
    "STATUSES",
    "PlannerConfig",
    "PathResult",
    "plan_path",
]

PLANNERS = ("rrtconnect", "rrt")
"""Names of the OMPL planners :func:`plan_path` can run."""

STATUSES = (
    "solved",
    "start_out_of_limits",
    "goal_out_of_limits",
    "start_in_collision",
    "goal_in_collision",
    "timeout",
    "dense_check_failed",
)
"""Every value :attr:`PathResult.status` can take."""


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of one planning query (each field documented below it)."""

    planner: str = "rrtconnect"
    """``"rrtconnect"`` (OMPL RRT-Connect) or ``"rrt"`` (OMPL RRT, the paper's planner)."""
    time_limit: float = 1.0
    """Wall-clock limit in [s] of the OMPL search (per attempt); running out is a failure."""
    resolution: float = 0.05
    """Largest joint-space step in [rad] (L2 over the 7 joints) between configurations checked
    along a motion during the search and the shortcutting."""
    simplify: bool = True
    """Shortcut the found path with OMPL's ``PathSimplifier``."""
    simplify_time: float = 0.1
    """Wall-clock limit in [s] of the shortcutting; rounds stop early once a round gains nothing."""
    simplify_rounds: int = 5
    """Most rounds of (vertex reduction, partial shortcut) in the shortcutting."""
    range: float = 0.0
    """Largest extension step in [rad] of the tree(s); 0 keeps OMPL's default (0.2 of the space's
    maximum extent, about 2.6 rad for the Panda)."""
    seed: int = 0
    """Seed (int >= 0) of OMPL's random number generator, set before every search; the same seed
    gives the same path as long as the search ends before ``time_limit``."""
    goal_bias: float = 0.05
    """Probability in [0, 1] that RRT samples the goal (RRT only)."""
    dense_check_resolution: float = DENSE_RESOLUTION
    """Joint-space step in [rad] of the dense ground-truth check of the final path."""
    try_straight_line: bool = True
    """Check the straight line first and return it when it is free."""
    max_repairs: int = 2
    """Re-plans with half the resolution after a failed dense check, before giving up."""

    def __post_init__(self):
        if self.planner not in PLANNERS:
            raise InvalidConfig(
                f"planner: {self.planner!r} not known; valid planners: {list(PLANNERS)}"
            )
        for name in ("time_limit", "resolution", "dense_check_resolution"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InvalidConfig(f"{name}: must be a finite number > 0, got {v!r}")
        for name in ("simplify_time", "range"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InvalidConfig(f"{name}: must be a finite number >= 0, got {v!r}")
        if not (0.0 <= self.goal_bias <= 1.0):
            raise InvalidConfig(f"goal_bias: must lie in [0, 1], got {self.goal_bias!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise InvalidConfig(f"seed: must be an int >= 0, got {self.seed!r}")
        if not (isinstance(self.max_repairs, int) and self.max_repairs >= 0):
            raise InvalidConfig(f"max_repairs: must be an int >= 0, got {self.max_repairs!r}")
        if not (isinstance(self.simplify_rounds, int) and self.simplify_rounds >= 0):
            raise InvalidConfig(
                f"simplify_rounds: must be an int >= 0, got {self.simplify_rounds!r}"
            )


@dataclass
class PathResult:
    """Outcome of one planning query.

    Attributes:
        success: whether a collision-free path was found (and passed the dense check).
        path: (N, 7) joint path in [rad] resampled at ``costs.RESAMPLE_STEP``, start and goal
            included; None on failure.
        raw_path: (K, 7) vertices of the path before resampling (after shortcutting); None on
            failure.
        cost: ``costs.path_cost(path)``: ``0.1 * path_len``, or ``costs.FAIL_COST`` on failure.
        path_len: number of waypoints of the resampled path (0 on failure).
        status: one of :data:`STATUSES`.
        solve_time: time in [s] spent inside OMPL's ``solve`` (all attempts).
        simplify_time: time in [s] spent shortcutting.
        total_time: wall-clock time in [s] of the whole query.
        n_checks: configurations collision-checked during the query.
        straight_line: whether the answer is the straight line from start to goal.
        attempts: OMPL searches run (0 when the straight line was free or an end was invalid).
        planner: the planner's name (``PlannerConfig.planner``).
        length: joint-space length in [rad] of the path (L2 per segment, summed; 0 on failure).
    """

    success: bool
    path: np.ndarray | None
    raw_path: np.ndarray | None
    cost: float
    path_len: int
    status: str
    solve_time: float
    simplify_time: float
    total_time: float
    n_checks: int
    straight_line: bool
    attempts: int
    planner: str
    length: float

    def to_dict(self, with_paths: bool = False) -> dict:
        """JSON-ready dict of the result; the paths (as lists) only when ``with_paths``."""
        d = asdict(self)
        for key in ("path", "raw_path"):
            v = d.pop(key)
            if with_paths:
                d[key] = None if v is None else np.asarray(v).tolist()
        return d


def _joint_bounds():
    from mjx_reorient.world.robot import JOINT_LOWER, JOINT_UPPER

    return np.asarray(JOINT_LOWER, dtype=float), np.asarray(JOINT_UPPER, dtype=float)


def _state_to_array(state) -> np.ndarray:
    return np.array([state[i] for i in range(7)])


def _ompl_search(
    checker: CollisionChecker,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    config: PlannerConfig,
    resolution: float,
    seed: int,
) -> tuple[np.ndarray | None, float, float]:
    """One OMPL search (+ shortcutting). Returns (vertices (K, 7) or None, solve s, simplify s)."""
    from ompl import util as ou

    level = ou.getLogLevel()
    try:
        # setSeed complains (an OMPL error message) once RNGs exist; reseeding still works
        ou.setLogLevel(ou.LogLevel.LOG_NONE)
        ou.RNG.setSeed(seed + 1)  # OMPL takes seed 0 to mean "random"
        ou.setLogLevel(ou.LogLevel.LOG_WARN)
        return _ompl_search_seeded(checker, q_start, q_goal, config, resolution)
    finally:
        ou.setLogLevel(level)


def _ompl_search_seeded(
    checker: CollisionChecker,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    config: PlannerConfig,
    resolution: float,
) -> tuple[np.ndarray | None, float, float]:
    from ompl import base as ob
    from ompl import geometric as og

    lower, upper = _joint_bounds()
    space = ob.RealVectorStateSpace(7)
    bounds = ob.RealVectorBounds(7)
    for i in range(7):
        bounds.setLow(i, float(lower[i]))
        bounds.setHigh(i, float(upper[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    raw_valid = checker._raw_valid
    motion_free = checker._motion_free

    def state_valid(state) -> bool:
        return raw_valid(_state_to_array(state))

    class _Motion(ob.MotionValidator):
        def checkMotion(self, s1, s2) -> bool:  # noqa: N802 (OMPL's name)
            return motion_free(_state_to_array(s1), _state_to_array(s2), resolution)

    si.setStateValidityChecker(state_valid)
    validator = _Motion(si)
    si.setMotionValidator(validator)
    si.setup()

    start = si.allocState()
    goal = si.allocState()
    for i in range(7):
        start[i] = float(q_start[i])
        goal[i] = float(q_goal[i])
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(start, goal)

    if config.planner == "rrt":
        planner = og.RRT(si)
        planner.setGoalBias(float(config.goal_bias))
    else:
        planner = og.RRTConnect(si)
    if config.range > 0:
        planner.setRange(float(config.range))
    planner.setProblemDefinition(pdef)
    planner.setup()

    t0 = time.perf_counter()
    planner.solve(float(config.time_limit))
    solve_time = time.perf_counter() - t0
    if not pdef.hasExactSolution():
        return None, solve_time, 0.0

    path = pdef.getSolutionPath()
    simplify_time = 0.0
    if config.simplify and config.simplify_rounds > 0 and path.getStateCount() > 2:
        t0 = time.perf_counter()
        ps = og.PathSimplifier(si)
        for _ in range(config.simplify_rounds):
            changed = ps.reduceVertices(path)
            changed = ps.partialShortcutPath(path) or changed
            if not changed or path.getStateCount() <= 2:
                break
            if time.perf_counter() - t0 > config.simplify_time:
                break
        ps.reduceVertices(path)
        simplify_time = time.perf_counter() - t0
    verts = np.array([_state_to_array(path.getState(i)) for i in range(path.getStateCount())])
    # OMPL returns copies of the start and goal states; pin them to the exact inputs
    verts[0], verts[-1] = q_start, q_goal
    return verts, solve_time, simplify_time


def _finish(
    checker: CollisionChecker,
    raw: np.ndarray | None,
    status: str,
    config: PlannerConfig,
    t_start: float,
    n0: int,
    solve_time: float = 0.0,
    simplify_time: float = 0.0,
    straight: bool = False,
    attempts: int = 0,
) -> PathResult:
    ok = raw is not None
    path = costs.resample_path(raw) if ok else None
    if ok:
        path[-1] = raw[-1]  # exactly the goal, not a + 1.0 * (b - a)
    length = float(np.sum(np.linalg.norm(np.diff(raw, axis=0), axis=1))) if ok else 0.0
    return PathResult(
        success=ok,
        path=path,
        raw_path=raw,
        cost=costs.path_cost(raw),
        path_len=costs.path_len(raw) if ok else 0,
        status=status,
        solve_time=solve_time,
        simplify_time=simplify_time,
        total_time=time.perf_counter() - t_start,
        n_checks=checker.stats.n_checks - n0,
        straight_line=straight,
        attempts=attempts,
        planner=config.planner,
        length=length,
    )


def plan_path(
    checker: CollisionChecker,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    config: PlannerConfig = PlannerConfig(),
) -> PathResult:
    """Plan a collision-free joint path from ``q_start`` to ``q_goal`` in the checker's scene.

    Args:
        checker: the scene's collision checker, in the state (free or holding) to plan for.
        q_start: (7,) start configuration in [rad].
        q_goal: (7,) goal configuration in [rad].
        config: planner settings.

    Returns:
        The :class:`PathResult`; on failure ``success`` is False, ``path`` None, ``cost``
        ``costs.FAIL_COST`` and ``status`` says why.

    Raises:
        InvalidConfig: if ``q_start`` or ``q_goal`` is not 7 finite numbers.
    """
    t_start = time.perf_counter()
    n0 = checker.stats.n_checks
    q_start = checker._check_q(q_start, "q_start")
    q_goal = checker._check_q(q_goal, "q_goal")
    if not checker.in_limits(q_start):
        return _finish(checker, None, "start_out_of_limits", config, t_start, n0)
    if not checker.in_limits(q_goal):
        return _finish(checker, None, "goal_out_of_limits", config, t_start, n0)
    if not checker._raw_valid(q_start):
        return _finish(checker, None, "start_in_collision", config, t_start, n0)
    if not checker._raw_valid(q_goal):
        return _finish(checker, None, "goal_in_collision", config, t_start, n0)

    dense = float(config.dense_check_resolution)
    if config.try_straight_line and checker._motion_free(q_start, q_goal, dense):
        line = np.stack([q_start, q_goal])
        return _finish(checker, line, "solved", config, t_start, n0, straight=True)

    solve_time = simplify_time = 0.0
    resolution = float(config.resolution)
    status = "timeout"
    for attempt in range(config.max_repairs + 1):
        raw, t_solve, t_simp = _ompl_search(
            checker, q_start, q_goal, config, resolution, config.seed + attempt
        )
        solve_time += t_solve
        simplify_time += t_simp
        if raw is None:
            status = "timeout"
            break
        if checker.check_path(raw, dense):
            return _finish(
                checker,
                raw,
                "solved",
                config,
                t_start,
                n0,
                solve_time,
                simplify_time,
                attempts=attempt + 1,
            )
        status = "dense_check_failed"
        resolution /= 2
    return _finish(
        checker, None, status, config, t_start, n0, solve_time, simplify_time, attempts=attempt + 1
    )
