"""The guarded set-down of physics execution (:mod:`mjx_reorient.motion.execution`).

The arm is a stiff position-controlled robot: when the held object sits lower in the hand than
the plan assumed (a start pose that settles before the grasp, a few tenths of a degree of turn in
the pads), the last millimetres of a set-down press it into the table with the arm's full
stiffness (a bottle 1.3 mm low was pressed with 125 N, 3.2 mm deep). A real robot sets down
*guarded*: it watches the external force on the hand (the Panda estimates it from its joint
torque sensors) and stops the descent once the table carries the object, then opens the hand.

:class:`SetDownGuard` does that for the move that ends in a release: it is armed once the object
has been lifted (``arm_height`` above its height at the move's start) and is within ``radius`` of
the plan's next placement; then, when the table's normal force on the object (what the wrist
senses beyond the object's weight) exceeds ``force`` [N], the move stops where the arm is
(the runner's ``hold_q``) and the arm holds that position through the release. Physics is unchanged: the
object is still held by friction only and set down by the arm.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["SetDownGuard"]


class SetDownGuard:
    """Stops a set-down move on contact force (one run's guard; see the module docstring)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        table_geom: int,
        is_object: np.ndarray,
        force: float,
        radius: float,
        arm_height: float = 0.005,
    ):
        self.model, self.table, self.is_object = model, int(table_geom), is_object
        self.force, self.radius, self.arm_height = float(force), float(radius), float(arm_height)
        self._f6 = np.zeros(6)
        self.spot: np.ndarray | None = None
        self.z0 = 0.0
        self.lifted = False
        self.stops: list[dict] = []  # one per guarded stop: time, force, object z

    def table_force(self, data: mujoco.MjData) -> float:
        """Total normal force [N] of the table on the object (0 without contact)."""
        n = data.ncon
        if not n:
            return 0.0
        g = data.contact.geom[:n]
        hit = ((g[:, 0] == self.table) & self.is_object[g[:, 1]]) | (
            (g[:, 1] == self.table) & self.is_object[g[:, 0]]
        )
        total = 0.0
        for i in np.nonzero(hit)[0]:
            mujoco.mj_contactForce(self.model, data, int(i), self._f6)
            total += float(self._f6[0])  # the contact frame's first axis is the normal
        return total

    def begin(self, spot_xy: np.ndarray, object_z: float) -> None:
        """A set-down move starts: the object is at height ``object_z``; it is to be set down
        at ``spot_xy``."""
        self.spot = np.asarray(spot_xy, dtype=float)[:2].copy()
        self.z0 = float(object_z)
        self.lifted = False

    def should_stop(self, data: mujoco.MjData, object_pos: np.ndarray) -> bool:
        """Call after each physics step of the set-down move: True once the move must stop."""
        if self.spot is None:
            return False
        self.lifted = self.lifted or bool(object_pos[2] > self.z0 + self.arm_height)
        if not self.lifted or np.linalg.norm(object_pos[:2] - self.spot) > self.radius:
            return False
        f = self.table_force(data)
        if f <= self.force:
            return False
        self.stops.append({"time": float(data.time), "force": f, "z": float(object_pos[2])})
        self.spot = None  # one stop per move
        return True

    def end(self) -> None:
        """The move ended (stopped or not)."""
        self.spot = None
        self.lifted = False
