"""How close the object resting at a pose is to the clutter (the true geometry, no padding).

A plan's rules (:func:`~mjx_reorient.motion.check.check_plan`) forbid the held object to touch
clutter at all: the grasp fixes the object where it rests, so an object that already penetrates
a clutter item at the start (or a goal that does) leaves no valid plan, whatever the grasp. The
solvers' verdict names that case (issue 17) instead of "not found".
"""

from __future__ import annotations

import mujoco
import numpy as np

from mjx_reorient.geometry import check_pose
from mjx_reorient.motion.contacts import CLUTTER

__all__ = ["clutter_clearance"]


def clutter_clearance(checker, pose: np.ndarray, max_distance: float = 0.05) -> tuple[float, str]:
    """Smallest signed distance [m] between the object resting at ``pose`` (7,) and any clutter
    item of ``checker``'s scene (negative: penetration), and that item's body name.

    Distances above ``max_distance`` are reported as ``max_distance`` (name ``""`` when no item
    is that close). The checker's own state is not changed (a private ``MjData``).

    Args:
        checker: a :class:`~mjx_reorient.motion.collision.CollisionChecker`.
        pose: (7,) object pose ``[x, y, z, qw, qx, qy, qz]``.
        max_distance: [m] search radius.
    """
    m = checker.model
    d = mujoco.MjData(m)
    d.qpos[:] = checker.data.qpos
    d.qpos[checker.object_qpos : checker.object_qpos + 7] = check_pose(pose, "object pose")
    mujoco.mj_kinematics(m, d)
    clutter = [int(g) for g in checker.env_geoms if checker.roles[g] == CLUTTER]
    best, name = float(max_distance), ""
    fromto = np.zeros(6)
    for a in checker.object_geoms:
        for b in clutter:
            dist = float(mujoco.mj_geomDistance(m, d, int(a), b, float(max_distance), fromto))
            if dist < best:
                best, name = dist, m.body(int(m.geom_bodyid[b])).name
    return best, name
