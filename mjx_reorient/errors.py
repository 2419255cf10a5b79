"""One error hierarchy for the project.

Every error the user can cause (a bad problem file, a broken mesh, an unreachable goal given as
input, a missing checkpoint, an invalid config) is a :class:`ReorientError`. The CLI turns these
into one line on stderr and a non-zero exit code; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

__all__ = [
    "ReorientError",
    "InvalidMesh",
    "InvalidProblem",
    "InvalidPose",
    "InvalidConfig",
    "InvalidPlan",
    "PlanningFailure",
    "MissingCheckpoint",
    "InvalidModel",
]


class ReorientError(Exception):
    """Base class of every error this package raises on purpose."""

    exit_code: int = 2


class InvalidMesh(ReorientError):
    """A mesh file that cannot become a usable object (unreadable, empty, zero volume, NaN)."""


class InvalidProblem(ReorientError):
    """A problem file that is malformed or describes an impossible scene."""


class InvalidPose(InvalidProblem):
    """A pose that is NaN, has a non-unit quaternion, or does not rest on the table."""


class InvalidConfig(ReorientError):
    """A configuration value outside its valid range."""


class InvalidPlan(ReorientError):
    """A plan file that is malformed or fails validation against its scene."""

    exit_code = 1


class PlanningFailure(ReorientError):
    """A planning query that found no solution (IK failure, planner time-out)."""

    exit_code = 1


class MissingCheckpoint(ReorientError):
    """A checkpoint directory that does not exist or is incomplete."""


class InvalidModel(ReorientError):
    """An exported model that is missing, truncated or does not match what its user expects."""
