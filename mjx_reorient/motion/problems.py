"""Random problems that a parallel gripper can start: a usable grasp at the start and at the goal.

:func:`sample_graspable_problem` wraps :func:`mjx_reorient.world.problem.sample_problem`: it
draws problems from deterministic sub-seeds of ``seed`` (the first is ``seed`` itself, so a
problem that already qualifies is the unrestricted sampler's) until one has at least one grasp
that is collision-free and reachable by collision-free IK with the object at the start pose and
at the goal pose (:func:`~mjx_reorient.motion.grasp_filter.pose_grasps`). Benchmarks then do not
mix in problems no solver could start. ``GraspableConfig(restricted=False)`` gives the
unrestricted sampler.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mjx_reorient.errors import InvalidConfig, InvalidProblem
from mjx_reorient.motion import grasps as grasplib
from mjx_reorient.motion.collision import DEFAULT_PADDING
from mjx_reorient.motion.grasp_filter import PoseFilter
from mjx_reorient.world.problem import Problem, SampleConfig, sample_problem

__all__ = ["GraspableConfig", "sample_graspable_problem", "graspable", "sub_seeds"]


@dataclass(frozen=True)
class GraspableConfig:
    """Settings of :func:`sample_graspable_problem`."""

    sample: SampleConfig = field(default_factory=SampleConfig)
    """How each candidate problem is drawn (objects, clutter, placement)."""
    grasp: grasplib.GraspConfig = field(
        default_factory=lambda: grasplib.GraspConfig(
            hand_margin=DEFAULT_PADDING + 0.001, pregrasp_distance=0.08, balance_rays=False
        )
    )
    """Grasp settings of the test; the default matches ES's (hand margin 1 mm above the
    planner's 4 mm collision padding, the sequence's 8 cm straight approach) without the
    bisector rays: the test the problem sets of BENCHMARKS.md (issue 9) were drawn with; a
    problem it accepts has grasps under the default settings too."""
    restricted: bool = True
    """False: return ``sample_problem(seed)`` unchanged (the unrestricted sampler)."""
    max_tries: int = 50
    """Sub-seeds tried before giving up with :class:`~mjx_reorient.errors.InvalidProblem`."""

    def __post_init__(self):
        if int(self.max_tries) != self.max_tries or self.max_tries < 1:
            raise InvalidConfig(f"max_tries must be an integer >= 1, got {self.max_tries!r}")
        if not isinstance(self.grasp, grasplib.GraspConfig):
            raise InvalidConfig(f"grasp: expected a GraspConfig, got {type(self.grasp).__name__}")


def sub_seeds(seed: int, n: int) -> list:
    """The seeds tried for ``seed``: ``seed`` itself, then ``[seed, 1]``, ``[seed, 2]``, ..."""
    return [seed] + [[seed, j] for j in range(1, n)]


def graspable(problem: Problem, config: grasplib.GraspConfig | None = None) -> bool:
    """Whether the problem has a usable grasp (free and IK-reachable) at its start and its goal."""
    pf = PoseFilter(problem, config=config or GraspableConfig().grasp)
    for pose in (problem.start_pose, problem.goal_pose):
        if len(pf.grasps_at(pose, ik=True, max_grasps=1)) == 0:
            return False
    return True


def sample_graspable_problem(
    seed: int, config: GraspableConfig = GraspableConfig(), object_name: str | None = None
) -> Problem:
    """A random problem with a usable grasp at the start and at the goal (module docstring).

    Deterministic in ``seed``.

    Args:
        seed: integer >= 0.
        config: sampler settings.
        object_name: a library object to use (None: a random one per sub-seed).

    Raises:
        InvalidConfig: a negative or non-integer seed.
        InvalidProblem: no sub-seed gave a graspable problem within ``config.max_tries``.
    """
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise InvalidConfig(f"seed must be an integer >= 0, got {seed!r}")
    seed = int(seed)
    if not config.restricted:
        return sample_problem(seed, config.sample, object_name)
    for s in sub_seeds(seed, config.max_tries):
        try:
            problem = sample_problem(s, config.sample, object_name)
        except InvalidProblem:
            continue  # that sub-seed could not place the object; the next one may
        if graspable(problem, config.grasp):
            return problem
    raise InvalidProblem(
        f"sample_graspable_problem(seed={seed}): none of {config.max_tries} sub-seeds gave a "
        "problem with a usable grasp at both the start and the goal"
    )
