"""The finger and arm commands of physics execution (:mod:`mjx_reorient.motion.execution`):
the force-controlled grip of a closed hand and the speed-ramped targets of an untimed move."""

from __future__ import annotations

import math

import mujoco
import numpy as np

__all__ = ["ForceGrip", "timed_targets"]


class ForceGrip:
    """Switches the ``fingers`` position actuator of ``model`` (a copy owned by one run) to force
    control and back. Under force control its force is ``biasprm[0] - kv qdot``: no gain, no
    stiffness, so the closed fingers press with a set force whatever their opening, as the Franka
    Hand's grasp does. One actuator drives both fingers through their coupling, so each pad
    presses with half its force: ``2 * grip_force`` is commanded."""

    def __init__(self, model: mujoco.MjModel, actuator: int, grip_force: float | None):
        self.model, self.act, self.force = model, int(actuator), grip_force
        self._pos = (  # the position-control parameters, restored at a release
            model.actuator_gainprm[actuator].copy(),
            model.actuator_biasprm[actuator].copy(),
            model.actuator_forcerange[actuator].copy(),
        )

    def begin(self, data: mujoco.MjData) -> float:
        """Force control at the fingers' present force (no jump); returns it [N]. A no-op
        without a ``grip_force``."""
        m, a = self.model, self.act
        f0 = float(data.actuator_force[a])
        if self.force is not None:
            peak = 2.0 * self.force
            m.actuator_gainprm[a, 0] = 0.0
            m.actuator_biasprm[a, :2] = (f0, 0.0)
            lo, hi = self._pos[2]
            m.actuator_forcerange[a] = (min(lo, -peak), max(hi, peak))
        return f0

    def ramp(self, f0: float, frac: float) -> None:
        """The closing force at ``frac`` (clipped to 1) of the way from ``f0`` to the grip."""
        peak = -2.0 * self.force
        self.model.actuator_biasprm[self.act, 0] = f0 + (peak - f0) * min(1.0, frac)

    def position(self) -> None:
        """Back to position control (the model's gains and force range)."""
        gain, bias, frange = self._pos
        self.model.actuator_gainprm[self.act] = gain
        self.model.actuator_biasprm[self.act] = bias
        self.model.actuator_forcerange[self.act] = frange


def timed_targets(path: np.ndarray, speed: float, accel: float | None, dt: float):
    """Actuator targets, one per physics step, along the waypoints ``path`` (N, 7) (from its
    first row): the path at ``speed`` (the fastest joint of each segment at it), targets linear
    within a segment; with ``accel``, the motion starts and ends with a linear speed ramp of
    ``speed / accel`` seconds (a triangle for a short path), so no joint's speed jumps there."""
    seg = np.abs(np.diff(path, axis=0)).max(axis=1) / speed  # full-speed time of each segment
    knots = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(knots[-1])
    if total <= 0.0:
        yield path[-1]
        return
    ramp = 0.0 if accel is None else speed / accel
    if ramp <= 0.0:  # constant speed, as many steps as the segments need
        for i in range(len(seg)):
            n = max(1, int(math.ceil(seg[i] / dt - 1e-9)))
            for k in range(1, n + 1):
                yield path[i] + (path[i + 1] - path[i]) * (k / n)
        return
    if total >= ramp:  # accelerate for ramp, cruise, decelerate for ramp
        peak, t_up, t_end = 1.0, ramp, total + ramp
    else:
        peak = math.sqrt(total / ramp)
        t_up = peak * ramp
        t_end = 2.0 * t_up
    n = max(1, int(math.ceil(t_end / dt - 1e-9)))
    t = np.arange(1, n + 1) * (t_end / n)
    a = peak / t_up  # path time gained per second, per second
    down = np.maximum(0.0, t - (t_end - t_up))
    tau = np.where(
        t < t_up, 0.5 * a * t**2, 0.5 * peak * t_up + peak * (t - t_up) - 0.5 * a * down**2
    )
    tau = np.minimum(tau, total)
    tau[-1] = total
    cols = [np.interp(tau, knots, path[:, j]) for j in range(path.shape[1])]
    yield from np.column_stack(cols)
