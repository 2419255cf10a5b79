"""Physics execution of plans in MuJoCo: the paper's "simulator interaction".

:func:`execute_plan` builds the problem's scene (:class:`mjx_reorient.world.scene.Scene`: robot at
``robot_q``, the object a free body at its start pose, gravity on) and runs ``mj_step`` while
the arm's position actuators (``actuator1..7``) track the plan's waypoints and the ``fingers``
actuator closes and opens the gripper. Nothing is welded or teleported: the fingers hold the
object by friction alone, so a plan that grasps badly, drops the object or drags it through
clutter fails here even when it passed :func:`mjx_reorient.motion.check.check_plan`.

Every simulation step's contacts are judged by the scene's
:class:`~mjx_reorient.motion.contacts.ContactPolicy`, in the gripper's state: ``FREE`` until a
grasp starts closing, ``HOLDING`` from then until a release has opened the fingers
(``HOLDING_ON_TABLE`` while the object is within ``lift_radius`` of where it was picked up or of
where the plan sets it down next). Success needs the object at the goal, no counted contact
(robot-table, robot-clutter, self-collision, robot-object outside the pads, pads-object while
not holding, held object-clutter, held object-table away from the pick and place spots) and no
drop (the object slipping in the grasp, losing either pad while carried, or falling after a
release). :attr:`ExecResult.failed_rules` names what failed.

By default a move's actuator targets run linearly between waypoints at ``max_joint_speed``, with
a speed ramp of ``max_joint_accel`` at the move's start and end, and the arm is waited for after
each move. A grasp closes the fingers under position control until they stop on the object, then
squeezes with ``grip_force`` (force control, the Franka Hand's 70 N) until the release. Given a timed trajectory
(:func:`mjx_reorient.motion.trajectory.time_plan`), :func:`execute_plan` instead follows its
samples at its rate, as a real Panda would (``follow_control``: PD or position targets), with the
fingers closing and opening during its grasp and release dwells and no waiting. A move that ends
in a release is a guarded set-down (``set_down_force``, :mod:`.execution_setdown`): it stops once
the table carries the object instead of pressing it in with the arm's stiffness.
"""

from __future__ import annotations

import copy
import math
import time
from pathlib import Path

import mujoco
import numpy as np

from mjx_reorient.errors import InvalidConfig, InvalidPlan
from mjx_reorient.motion.contacts import ContactPolicy, ContactState
from mjx_reorient.motion.execution_config import ExecConfig, ExecResult
from mjx_reorient.motion.execution_follow import TimedFollow
from mjx_reorient.motion.execution_grip import ForceGrip, timed_targets
from mjx_reorient.motion.execution_setdown import SetDownGuard
from mjx_reorient.motion.plan import Plan, Step, pose_error
from mjx_reorient.motion.recorder import VideoRecorder
from mjx_reorient.world import robot
from mjx_reorient.world.problem import Problem

__all__ = ["ExecConfig", "ExecResult", "execute_plan"]


class _Runner(TimedFollow):
    """One physics run: the scene, the actuator ids and the contact/drop monitors."""

    def __init__(
        self, problem: Problem, config: ExecConfig, video, placements, scene=None, rate=None
    ):
        from mjx_reorient.world.scene import Scene

        self.cfg = config
        self.problem = problem
        self.scene = Scene(problem) if scene is None else scene
        # a copy: the physics options below must not leak into the shared scene
        m = self.model = copy.copy(self.scene.model)
        if config.timestep is not None:
            m.opt.timestep = config.timestep
        self.substeps = 1  # physics steps per trajectory sample
        if rate is not None:  # a timed trajectory: physics at its rate, or a whole multiple of it
            period = 1.0 / rate
            if period < m.opt.timestep:
                m.opt.timestep = period
            else:
                self.substeps = int(round(period / m.opt.timestep))
                m.opt.timestep = period / self.substeps
        if config.impratio is not None:
            m.opt.impratio = config.impratio
        if config.noslip_iterations is not None:
            m.opt.noslip_iterations = int(config.noslip_iterations)
        if config.elliptic_cone is not None:
            m.opt.cone = (
                mujoco.mjtCone.mjCONE_ELLIPTIC
                if config.elliptic_cone
                else mujoco.mjtCone.mjCONE_PYRAMIDAL
            )
        self.policy = ContactPolicy.of(self.scene, config.table_tolerance)
        self.pad_sets = [np.asarray(p, dtype=int) for p in self.policy.pads]
        pads = [int(g) for p in self.policy.pads for g in p]
        if config.pad_priority:
            m.geom_priority[pads] = np.maximum(m.geom_priority[pads], 1)
        if config.grip_friction is not None:
            for g in [*pads, *self.scene.object_geoms]:
                m.geom_friction[g, 0] = config.grip_friction
        self.data = d = mujoco.MjData(m)
        self.dt = float(m.opt.timestep)
        self.arm_act = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in robot.ARM_ACTUATORS]
        )
        self.finger_act = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, robot.FINGER_ACTUATOR)
        if np.any(self.arm_act < 0) or self.finger_act < 0:
            raise InvalidConfig(
                f"the scene lacks the actuators {list(robot.ARM_ACTUATORS)} / {robot.FINGER_ACTUATOR!r}"
            )
        # position actuators: force = kp ctrl - kp q - kv qdot (gainprm[0] = kp, biasprm[2] = -kv)
        self.kv_over_kp = -m.actuator_biasprm[self.arm_act, 2] / m.actuator_gainprm[self.arm_act, 0]
        self.ctrl_lo = m.actuator_ctrlrange[self.arm_act, 0].copy()
        self.ctrl_hi = m.actuator_ctrlrange[self.arm_act, 1].copy()
        self._acc = np.zeros(m.nv)  # feedforward: M(q) qdd of the arm's dofs
        self._tau = np.zeros(m.nv)
        joints = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot.ARM_JOINTS]
        self.arm_dof = np.array([m.jnt_dofadr[j] for j in joints])
        fj = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot.FINGER_JOINTS]
        self.finger_dof = np.array([m.jnt_dofadr[j] for j in fj])
        self.grip = ForceGrip(m, self.finger_act, config.grip_force)
        self.tcp = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)
        self.is_object = np.zeros(m.ngeom, dtype=bool)
        self.is_object[self.scene.object_geoms] = True
        self.oq = self.scene.object_qpos
        self.obj_body = self.scene.object_body
        self.guard = (
            None
            if config.set_down_force is None
            else SetDownGuard(
                m, self.scene.table_geom, self.is_object, config.set_down_force, config.lift_radius
            )
        )
        self.hold_q: np.ndarray | None = None  # where a guarded set-down stopped the arm
        self._zero7 = np.zeros(7)

        # the start state from the problem, not from scene.data, which a shared scene's other
        # users (IK, the planner) may have moved
        d.qpos[:] = m.qpos0
        q0 = problem.robot_q if problem.robot_q is not None else robot.HOME_Q
        d.qpos[self.scene.arm_qpos] = q0
        d.qpos[self.scene.finger_qpos] = robot.FINGER_MAX
        d.qpos[self.oq : self.oq + 7] = problem.start_pose
        d.ctrl[self.arm_act] = d.qpos[self.scene.arm_qpos]
        d.ctrl[self.finger_act] = robot.FINGER_MAX
        mujoco.mj_forward(m, d)

        self.hit_time: float | None = None
        self.hit_geoms: tuple[str, str] | None = None
        self.first: dict[str, dict] = {}  # rule -> its first violation
        self.state = ContactState.FREE
        self.placements = [np.asarray(p, dtype=float) for p in placements]
        self.n_released = 0
        self.spots: list[np.ndarray] = []  # xy where the held object may touch the table
        self.carrying = False  # between a grasp's end and its release: pads must hold
        self.pad_seen = np.zeros(2)  # last time each pad touched the object while carrying
        self.drop_time: float | None = None
        self.drop_why = ""
        self.grasp_rel: np.ndarray | None = None  # object origin in the tcp frame while held
        self.release_z: float | None = None  # object z at the last release
        self.max_track = 0.0
        self.recorder = (  # a path, or a recorder object (mjx_reorient.viz.render.PlanRecorder)
            None
            if video is None
            else video
            if hasattr(video, "tick")
            else VideoRecorder(m, video, config)
        )

    # -- monitors -----------------------------------------------------------------------------

    def object_in_tcp(self) -> np.ndarray:
        """Position (3,) of the object's origin in the tcp frame, in [m] (from the last kinematics
        pass, so tcp and object are of the same instant)."""
        d = self.data
        r = d.site_xmat[self.tcp].reshape(3, 3)
        return r.T @ (d.xpos[self.obj_body] - d.site_xpos[self.tcp])

    def object_pose(self) -> np.ndarray:
        return self.data.qpos[self.oq : self.oq + 7].copy()

    def _object_pos(self) -> np.ndarray:
        return self.data.qpos[self.oq : self.oq + 3]

    def _guard_begin(self) -> SetDownGuard | None:
        """Arm the set-down guard for the move now starting (None without one)."""
        if self.guard is not None:
            nxt = self.placements[min(self.n_released, len(self.placements) - 1)]
            self.guard.begin(nxt[:2], float(self._object_pos()[2]))
        return self.guard

    def step(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_step(m, d)
        t = float(d.time)
        if d.ncon:
            self._judge_contacts(t)
        if self.carrying:
            g = d.contact.geom[: d.ncon]
            for k, pads in enumerate(self.pad_sets):
                touch = (np.isin(g[:, 0], pads) & self.is_object[g[:, 1]]) | (
                    np.isin(g[:, 1], pads) & self.is_object[g[:, 0]]
                )
                if touch.any():
                    self.pad_seen[k] = t
            if self.drop_time is None and t - self.pad_seen.min() > self.cfg.pad_loss_time:
                self.drop_time = t
                self.drop_why = "left the finger pads"
        if self.drop_time is None:
            if self.grasp_rel is not None:
                if np.linalg.norm(self.object_in_tcp() - self.grasp_rel) > self.cfg.slip_tol:
                    self.drop_time = t
                    self.drop_why = "slipped in the grasp"
            elif (
                self.release_z is not None
                and d.qpos[self.oq + 2] < self.release_z - self.cfg.fall_tol
            ):
                self.drop_time = t
                self.drop_why = "fell after the release"
        if self.recorder is not None:
            self.recorder.tick(d)

    def _judge_contacts(self, t: float) -> None:
        d, m = self.data, self.model
        state = self.state
        if state == ContactState.HOLDING and self.spots:
            xy = d.qpos[self.oq : self.oq + 2]
            if min(float(np.linalg.norm(xy - s)) for s in self.spots) <= self.cfg.lift_radius:
                state = ContactState.HOLDING_ON_TABLE
        for v in self.policy.violations(d, state, max_dist=-self.cfg.contact_tol):
            if v.rule in self.first:
                continue
            n1 = m.geom(v.geom1).name or f"geom {v.geom1}"
            n2 = m.geom(v.geom2).name or f"geom {v.geom2}"
            self.first[v.rule] = {
                "rule": v.rule,
                "time": t,
                "geom1": n1,
                "geom2": n2,
                "depth": max(0.0, -v.dist),
            }
            if v.rule in ("robot-table", "robot-clutter") and self.hit_time is None:
                self.hit_time = t
                self.hit_geoms = (n1, n2)

    def run_for(self, seconds: float) -> None:
        for _ in range(int(round(seconds / self.dt))):
            self.step()

    # -- steps --------------------------------------------------------------------------------

    def move(self, q: np.ndarray, set_down: bool = False) -> bool:
        """Track waypoints (N, 7); True if the arm converged on the last one. A ``set_down``
        move (one that ends in a release) is guarded: it stops where the table's force on the
        object passes ``set_down_force`` (then True once the arm is still)."""
        d, cfg = self.data, self.cfg
        arm = self.scene.arm_qpos
        path = np.vstack([d.ctrl[self.arm_act], q])
        guard = self._guard_begin() if set_down else None
        goal = q[-1]
        for target in timed_targets(path, cfg.max_joint_speed, cfg.max_joint_accel, self.dt):
            d.ctrl[self.arm_act] = target
            self.step()
            self.max_track = max(self.max_track, float(np.abs(d.qpos[arm] - target).max()))
            if guard is not None and guard.should_stop(d, self._object_pos()):
                goal = d.ctrl[self.arm_act] = d.qpos[arm].copy()  # stop where the arm is
                break
        if guard is not None:
            guard.end()
        for _ in range(int(round(cfg.converge_timeout / self.dt))):
            if (
                np.abs(d.qpos[arm] - goal).max() < cfg.converge_tol
                and np.abs(d.qvel[self.arm_dof]).max() < cfg.converge_vel
            ):
                return True
            self.step()
        return bool(np.abs(d.qpos[arm] - goal).max() < cfg.converge_tol)

    def grasp(self, width: float) -> None:
        d, cfg = self.data, self.cfg
        start, target = self._grasp_begin(width)
        n = max(1, int(round(cfg.close_time / self.dt)))
        for k in range(1, n + 1):
            d.ctrl[self.finger_act] = start + (target - start) * (k / n)
            self.step()
        still, need = 0, max(1, int(round(cfg.stop_time / self.dt)))
        for _ in range(int(round(cfg.grasp_timeout / self.dt))):
            still = still + 1 if np.abs(d.qvel[self.finger_dof]).max() < cfg.finger_stop_vel else 0
            if still >= need:
                break
            self.step()
        n = int(round(cfg.grip_ramp / self.dt)) if cfg.grip_force is not None else 0
        f0 = self.grip.begin(self.data)
        for k in range(1, n + 1):
            self.grip.ramp(f0, k / n)
            self.step()
        self._grasp_end()

    def _grasp_begin(self, width: float) -> tuple[float, float]:
        """Enter the holding state; returns the finger target's (start, end) of the close [m]."""
        d = self.data
        self.state = ContactState.HOLDING
        nxt = self.placements[min(self.n_released, len(self.placements) - 1)]
        self.spots = [d.qpos[self.oq : self.oq + 2].copy(), nxt[:2].copy()]
        return float(d.ctrl[self.finger_act]), max(0.0, width / 2 - self.cfg.grasp_squeeze)

    def _grasp_end(self) -> None:
        """The fingers are closed: from now on the object must stay where the grasp put it."""
        self.grasp_rel = self.object_in_tcp()
        self.release_z = None
        self.carrying = True
        self.pad_seen[:] = float(self.data.time)

    def release(self, width: float | None) -> None:
        self._release_begin(width)
        self.run_for(self.cfg.release_time)
        self._release_end()

    def _release_begin(self, width: float | None) -> None:
        self.grasp_rel = None
        self.carrying = False
        self.release_z = float(self.data.qpos[self.oq + 2])
        self.grip.position()
        opening = robot.MAX_OPENING if width is None else float(width)
        self.data.ctrl[self.finger_act] = min(max(opening / 2, 0.0), robot.FINGER_MAX)

    def _release_end(self) -> None:
        self.state = ContactState.FREE
        self.spots = []
        self.n_released += 1


def execute_plan(
    plan: Plan,
    problem: Problem,
    config: ExecConfig = ExecConfig(),  # noqa: B008 (frozen)
    video: str | Path | None = None,
    scene=None,
    trajectory=None,
) -> ExecResult:
    """Run a plan in MuJoCo physics and measure where the object ends up.

    Each ``move`` has the arm's position actuators follow the waypoints, time-parameterised at
    ``config.max_joint_speed`` (targets interpolated linearly), then waits until the arm
    converges; a ``grasp`` ramps the ``fingers`` target to ``width / 2 - grasp_squeeze`` and waits
    until the fingers stop; a ``release`` opens them (fully, unless the step gives a width) and
    waits ``release_time``. The object is held by contact friction only.

    Success iff the object ends within ``config.pos_tol`` (1 cm) and ``config.rot_tol``
    (10 deg) of the goal pose, after ``final_settle`` seconds, no contact counted by the contact
    policy ever happened (see the module docstring) and the object was never dropped.

    Args:
        plan: the plan (``no_solution`` plans fail at once).
        problem: the problem it solves.
        config: settings.
        video: optional output path, or a recorder object with ``tick(data)``,
            ``keyframe(data, label)``, ``close()`` and ``output`` (e.g.
            :class:`mjx_reorient.viz.render.PlanRecorder`). ``*.gif``: an animated GIF (Pillow) of frames every
            ``1 / video_fps`` simulated seconds; otherwise an MP4 when ``imageio`` with ffmpeg is
            installed, else a folder (the path without its suffix) of PNG keyframes: the start,
            one after each step, the end. Rendering needs ``MUJOCO_GL`` set before ``mujoco``
            is imported (osmesa on CPU machines).
        scene: the problem's :class:`~mjx_reorient.world.scene.Scene`, if already built (its
            model is copied, never modified).
        trajectory: the plan's timed trajectory
            (:class:`~mjx_reorient.motion.trajectory.Trajectory`, from ``time_plan(plan.steps,
            problem.robot_q)``): the arm then follows its samples at its rate instead
            (``config.follow_control``; physics steps at the rate, or a whole number of steps
            per sample when the rate is below the model's), the fingers close during a grasp's
            dwell and open at a release's; no waiting for convergence.

    Returns:
        An :class:`ExecResult`.
    """
    t0 = time.perf_counter()
    if plan.status != "solved" or not plan.steps:
        pose = np.asarray(problem.start_pose, float)
        dp, dr = pose_error(pose, problem.goal_pose)
        why = (
            f"the plan has no solution: {plan.reason}"
            if plan.status != "solved"
            else "the plan has no steps"
        )
        return ExecResult(
            success=False,
            final_pose=pose,
            pos_err=dp,
            rot_err=dr,
            arm_hit_obstacle=False,
            first_hit_time=None,
            first_hit_geoms=None,
            object_dropped=False,
            drop_time=None,
            sim_time=0.0,
            wall_time=time.perf_counter() - t0,
            reason=why,
            failed_rules=["no-solution"],
        )
    placements = [*plan.reorientation_poses, problem.goal_pose]
    if trajectory is not None:
        from mjx_reorient.motion.trajectory import trajectory_mismatch

        q0 = problem.robot_q if problem.robot_q is not None else robot.HOME_Q
        why = trajectory_mismatch(trajectory, plan.steps, q0)
        if why is not None:
            raise InvalidPlan(f"the trajectory does not time this plan: {why}")
    rate = None if trajectory is None else trajectory.rate
    run = _Runner(problem, config, video, placements, scene, rate=rate)
    unconverged: list[int] = []
    try:
        if run.recorder is not None:
            run.recorder.keyframe(run.data, "start")
        run.run_for(config.start_settle)
        for i, step in enumerate(plan.steps):
            down = i + 1 < len(plan.steps) and plan.steps[i + 1].kind == "release"
            if trajectory is None:
                _do_step(run, i, step, unconverged, down)
            else:
                _follow_step(run, trajectory, i, step, unconverged, down)
            if run.recorder is not None:
                run.recorder.keyframe(run.data, f"step{i:02d}_{step.kind}")
        run.run_for(config.final_settle)
        if run.recorder is not None:
            run.recorder.keyframe(run.data, "end")
    finally:
        if run.recorder is not None:
            run.recorder.close()
    pose = run.object_pose()
    pose[3:] /= np.linalg.norm(pose[3:])
    dp, dr = pose_error(pose, problem.goal_pose)
    hit = run.hit_time is not None
    at_goal = dp <= config.pos_tol and dr <= config.rot_tol
    events = sorted(run.first.values(), key=lambda v: v["time"])
    failed = [v["rule"] for v in events]
    reasons = [
        f"{v['rule']}: '{v['geom1']}' touched '{v['geom2']}' at t = {v['time']:.3f} s "
        f"({v['depth'] * 1000:.1f} mm deep)"
        for v in events
    ]
    if run.drop_time is not None:
        failed.append("dropped")
        reasons.append(f"the object {run.drop_why} at t = {run.drop_time:.3f} s (dropped)")
    if not at_goal:
        failed.append("not-at-goal")
        reasons.append(
            f"the object ended {dp * 1000:.1f} mm / {math.degrees(dr):.1f} deg from the goal "
            f"(tolerance {config.pos_tol * 1000:.0f} mm / {math.degrees(config.rot_tol):.0f} deg)"
        )
    return ExecResult(
        success=not failed,
        final_pose=pose,
        pos_err=dp,
        rot_err=dr,
        arm_hit_obstacle=hit,
        first_hit_time=run.hit_time,
        first_hit_geoms=run.hit_geoms,
        object_dropped=run.drop_time is not None,
        drop_time=run.drop_time,
        sim_time=float(run.data.time),
        wall_time=time.perf_counter() - t0,
        reason="; ".join(reasons) if reasons else "success",
        max_tracking_err=run.max_track,
        unconverged_moves=unconverged,
        failed_rules=failed,
        violations=events,
        set_down_stops=[] if run.guard is None else run.guard.stops,
        video=run.recorder.output if run.recorder is not None else None,
    )


def _do_step(run: _Runner, i: int, step: Step, unconverged: list[int], down: bool) -> None:
    if step.kind == "move":
        if not run.move(step.q, down):
            unconverged.append(i)
    elif step.kind == "grasp":
        run.grasp(float(step.width))
    else:
        run.release(step.width)


def _follow_step(
    run: _Runner, traj, i: int, step: Step, unconverged: list[int], down: bool
) -> None:
    rows = traj.step_samples(i)
    if step.kind == "move":
        if not run.follow_move(traj, rows, down):
            unconverged.append(i)
    elif step.kind == "grasp":
        run.follow_grasp(traj, rows, float(step.width))
    else:
        run.follow_release(traj, rows, step.width)
