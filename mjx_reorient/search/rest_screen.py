"""The anytime solver's check that the object rests at a chain's intermediate placements.

A reorientation sets the object down at an intermediate pose and lets go; if the object alone
does not stay there in MuJoCo (:func:`~mjx_reorient.motion.at_rest.settle`: beyond the
1 cm / 10 deg within which ``execute`` counts an object at a pose), the next grasp closes on an
object that has rolled away, and the plan, valid for ``check``, fails in physics (novel_dev2
n023_lumpy's 4-pose chain put it on a hull face it leaves by 30 deg). Such a chain is screened
out like one the exact pre-filter rejects: its set-down into that pose counts as failed, for
every chain sharing it. Each pose is settled once (a few tens of ms, cached by mesh and pose, the
same for every yaw and spot of a resting orientation), and only for chains that passed the exact
pre-filter, i.e. about to be planned.
"""

from __future__ import annotations

import time

from mjx_reorient.motion.at_rest import settle
from mjx_reorient.search.chains import OutOfTime

__all__ = ["REASON", "unrest"]

REASON = "placement_not_at_rest"
"""The failure reason counted in ``plan.stats["failures"]``."""


def unrest(search, ks) -> int | None:
    """Index in the chain's segments of the set-down into the first intermediate pose of
    candidate rows ``ks`` the object alone does not stay at, or None. Raises OutOfTime."""
    memo = search.__dict__.setdefault("_at_rest", {})
    p = search.problem
    for j, k in enumerate(ks):
        if k not in memo:
            if time.perf_counter() >= search.deadline:
                raise OutOfTime
            memo[k] = settle(p.obj, search.book.pose(k), p.table.height).at_rest()
        if not memo[k]:
            return 2 * j + 1  # segments: pick, place into P_1, pick at P_1, place into P_2, ..
    return None
