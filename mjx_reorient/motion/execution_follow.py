"""Following a timed trajectory in physics execution (:mod:`mjx_reorient.motion.execution`): the
arm's targets from the trajectory's samples at its rate, the fingers during the grasp and release
dwells. A mixin of the execution's runner (it uses the runner's model, data, actuators and grasp
bookkeeping)."""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["TimedFollow"]


class TimedFollow:
    """The timed-trajectory steps of the execution runner."""

    def _track(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray | None = None) -> None:
        """Hold the arm's actuator targets on one trajectory sample for ``1 / rate`` seconds;
        in ``"pd"`` mode with the feedforward torque ``M(q) qdd`` of the sample's acceleration
        (gravity is compensated by the model, ``gravcomp``)."""
        d, m = self.data, self.model
        pd = self.cfg.follow_control == "pd"
        ctrl = q + self.kv_over_kp * qd if pd else q
        d.ctrl[self.arm_act] = np.clip(ctrl, self.ctrl_lo, self.ctrl_hi)
        ff = pd and qdd is not None and bool(np.any(qdd))
        for _ in range(self.substeps):
            if ff:
                self._acc[self.arm_dof] = qdd
                mujoco.mj_mulM(m, d, self._tau, self._acc)
                d.qfrc_applied[self.arm_dof] = self._tau[self.arm_dof]
            self.step()
            self.max_track = max(
                self.max_track, float(np.abs(d.qpos[self.scene.arm_qpos] - q).max())
            )
        if ff:
            d.qfrc_applied[self.arm_dof] = 0.0

    def follow_move(self, traj, rows: np.ndarray, set_down: bool = False) -> bool:
        """Follow a move's samples; True if the arm is within ``converge_tol`` of the last one
        when they end (no waiting: the trajectory's time is the robot's). A ``set_down`` move
        (one that ends in a release) is guarded: once the guard stops it, the arm holds where it
        is for the move's remaining samples and the release's dwell."""
        self.hold_q = None
        guard = self._guard_begin() if set_down else None
        for r in rows:
            if self.hold_q is not None:
                self._track(self.hold_q, self._zero7)
                continue
            self._track(traj.q[r], traj.qd[r], traj.qdd[r])
            if guard is not None and guard.should_stop(self.data, self._object_pos()):
                self.hold_q = self.data.qpos[self.scene.arm_qpos].copy()
        if guard is not None:
            guard.end()
        if not len(rows) or self.hold_q is not None:
            return True
        return bool(
            np.abs(self.data.qpos[self.scene.arm_qpos] - traj.q[rows[-1]]).max()
            < self.cfg.converge_tol
        )

    def follow_grasp(self, traj, rows: np.ndarray, width: float) -> None:
        """A grasp's dwell: the arm holds still, the fingers close over ``close_time`` (or the
        dwell, if shorter) and stay closed; the dwell's last ``grip_ramp`` seconds ramp up the
        grip force."""
        start, target = self._grasp_begin(width)
        ramp = int(round(self.cfg.grip_ramp * traj.rate)) if self.cfg.grip_force else 0
        ramp = min(ramp, max(0, len(rows) - 1))  # the squeeze takes the dwell's last samples
        close = len(rows) - ramp
        n = max(1, min(close, int(round(self.cfg.close_time * traj.rate))))
        f0 = 0.0
        for k, r in enumerate(rows, 1):
            if k <= close:
                self.data.ctrl[self.finger_act] = start + (target - start) * min(1.0, k / n)
            else:
                if k == close + 1:
                    f0 = self.grip.begin(self.data)
                self.grip.ramp(f0, (k - close) / ramp)
            self._track(traj.q[r], traj.qd[r])
        if not ramp:
            f0 = self.grip.begin(self.data)
            if self.cfg.grip_force is not None:
                self.grip.ramp(f0, 1.0)
        self._grasp_end()

    def follow_release(self, traj, rows: np.ndarray, width: float | None) -> None:
        self._release_begin(width)
        for r in rows:  # after a guarded stop the arm stays where the table stopped it
            if self.hold_q is not None:
                self._track(self.hold_q, self._zero7)
            else:
                self._track(traj.q[r], traj.qd[r])
        self._release_end()
