"""Physics execution of plans in MuJoCo: the paper's "simulator interaction".

:func:`execute_plan` builds the problem's scene (:class:`mjx_reorient.world.scene.Scene`: robot at
``robot_q``, the object a free body at its start pose, gravity on) and runs ``mj_step`` while
the arm's position actuators (``actuator1..7``) track the plan's waypoints and the ``fingers``
actuator closes and opens the gripper. Nothing is welded or teleported: the fingers hold the
object by friction alone, so a plan that grasps badly, drops the object or drags it through
clutter fails here even when it passed :func:`mjx_reorient.motion.plan.check_plan`.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion.plan import Plan, Step, pose_error
from mjx_reorient.world import robot
from mjx_reorient.world.problem import Problem

__all__ = ["ExecConfig", "ExecResult", "execute_plan"]


@dataclass(frozen=True)
class ExecConfig:
    """Settings of :func:`execute_plan`."""

    timestep: float | None = None
    """Physics timestep in [s]; None keeps the model's (0.002 s)."""
    max_joint_speed: float = 1.0
    """Speed limit in [rad/s] of every arm joint; each segment between waypoints lasts
    ``max |dq| / max_joint_speed`` and the actuator targets move linearly along it."""
    converge_tol: float = 2e-3
    """After a move the arm has converged when every joint is within this of the last
    waypoint, in [rad] ..."""
    converge_vel: float = 0.02
    """... and every joint is slower than this, in [rad/s]."""
    converge_timeout: float = 1.5
    """Longest wait in [s] for the arm to converge after a move."""
    grasp_squeeze: float = 0.01
    """At a grasp each finger's target is ``width / 2 - grasp_squeeze`` [m] (at least 0), so the
    position actuator squeezes with about ``kp * grasp_squeeze`` (10 N with kp = 1000 N/m)."""
    close_time: float = 0.25
    """Time in [s] over which the finger target ramps closed."""
    grasp_timeout: float = 1.0
    """Longest wait in [s] after the ramp for the fingers to stop."""
    finger_stop_vel: float = 0.002
    """The fingers have stopped when both are slower than this, in [m/s], for ``stop_time``."""
    stop_time: float = 0.05
    """How long in [s] the fingers must be still to count as stopped."""
    release_time: float = 0.4
    """Time in [s] the fingers get to open at a release before the next step."""
    start_settle: float = 0.2
    """Time in [s] simulated before the first step (the object settles onto the table)."""
    final_settle: float = 1.0
    """Time in [s] simulated after the last step before the object's pose is measured."""
    pos_tol: float = 0.01
    """Success: the object ends within this distance of the goal, in [m] ..."""
    rot_tol: float = math.radians(10.0)
    """... and within this angle of the goal orientation, in [rad]."""
    slip_tol: float = 0.02
    """While held, the object counts as dropped if its origin moves this far in the tcp frame,
    in [m], from where the grasp put it."""
    fall_tol: float = 0.02
    """After a release the object counts as dropped if it falls this far, in [m]."""
    impratio: float | None = None
    """``model.opt.impratio`` override (the Panda model sets 10); None keeps the model's."""
    noslip_iterations: int | None = 5
    """``model.opt.noslip_iterations`` override (None keeps the model's, 0). MuJoCo's soft
    contacts let a held object creep under sustained load; the noslip pass removes most of it.
    On 7 ES plans (seeds 3-13 of ``sample_problem``) the defaults succeeded 7/7; noslip 0: 6/7;
    no pad priority: 6/7; neither: 5/7 (failures 11-18 mm off the goal)."""
    elliptic_cone: bool | None = None
    """Force elliptic (True) or pyramidal (False) friction cones; None keeps the model's."""
    pad_priority: bool = True
    """Give the finger pads contact priority (``geom_priority = 1``), so pad-object contacts
    use the pads' parameters (friction 1.2 / 0.02, solref 0.004 s) instead of a mix with the
    object's softer default solref (0.02 s). With the mix a round object in a tilted grasp crept
    16.5 mm along the pads during a 3.5 s carry (noslip did not help); with priority, 3 mm."""
    grip_friction: float | None = None
    """Sliding friction coefficient set on the finger pads and the object's geoms; None keeps
    the model's (pads 1.2, object 1.0)."""
    video_fps: float = 30.0
    """Frames per second of a video (a frame every ``1 / video_fps`` simulated seconds)."""
    video_size: tuple[int, int] = (640, 480)
    """Width and height in pixels of video frames."""

    def __post_init__(self):
        for name in (
            "max_joint_speed",
            "converge_tol",
            "converge_vel",
            "finger_stop_vel",
            "pos_tol",
            "rot_tol",
            "slip_tol",
            "fall_tol",
            "video_fps",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidConfig(f"ExecConfig.{name} must be a positive number, got {v!r}")
        for name in (
            "converge_timeout",
            "grasp_squeeze",
            "close_time",
            "grasp_timeout",
            "stop_time",
            "release_time",
            "start_settle",
            "final_settle",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidConfig(f"ExecConfig.{name} must be a number >= 0, got {v!r}")
        if self.timestep is not None and not (
            math.isfinite(self.timestep) and 0 < self.timestep <= 0.01
        ):
            raise InvalidConfig(
                f"ExecConfig.timestep must be in (0, 0.01] s, got {self.timestep!r}"
            )
        if self.impratio is not None and not self.impratio >= 1:
            raise InvalidConfig(f"ExecConfig.impratio must be >= 1, got {self.impratio!r}")
        if self.grip_friction is not None and not (
            math.isfinite(self.grip_friction) and self.grip_friction >= 0
        ):
            raise InvalidConfig(
                f"ExecConfig.grip_friction must be >= 0, got {self.grip_friction!r}"
            )
        if self.noslip_iterations is not None and not self.noslip_iterations >= 0:
            raise InvalidConfig(
                f"ExecConfig.noslip_iterations must be >= 0, got {self.noslip_iterations!r}"
            )


@dataclass
class ExecResult:
    """Outcome of :func:`execute_plan`."""

    success: bool
    """The object ended within ``pos_tol`` / ``rot_tol`` of the goal (1 cm / 10 deg by default)
    and no robot geom ever touched the table or clutter."""
    final_pose: np.ndarray
    """The object's pose at the end, shape (7,), ``[x, y, z, qw, qx, qy, qz]``."""
    pos_err: float
    """Distance of ``final_pose`` from the goal position in [m]."""
    rot_err: float
    """Angle of ``final_pose`` from the goal orientation in [rad]."""
    arm_hit_obstacle: bool
    """Some robot geom touched the table or clutter during the run."""
    first_hit_time: float | None
    """Simulated time in [s] of the first such contact, or None."""
    first_hit_geoms: tuple[str, str] | None
    """Names (robot geom, obstacle geom) of the first such contact, or None."""
    object_dropped: bool
    """The object slipped out of the grasp (``slip_tol``) or fell after a release (``fall_tol``)."""
    drop_time: float | None
    """Simulated time in [s] the drop was detected, or None."""
    sim_time: float
    """Simulated time in [s]."""
    wall_time: float
    """Wall-clock time in [s] of the run (rendering included)."""
    reason: str
    """``"success"`` or why the run failed, in words."""
    max_tracking_err: float = 0.0
    """Largest deviation in [rad] of an arm joint from its actuator target during the moves."""
    unconverged_moves: list[int] = field(default_factory=list)
    """Indices of move steps after which the arm did not converge within the timeout."""
    video: str | None = None
    """Path of the video or keyframe folder written, or None."""

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        d = asdict(self)
        d["final_pose"] = [float(v) for v in self.final_pose]
        d["first_hit_geoms"] = list(self.first_hit_geoms) if self.first_hit_geoms else None
        return d


class _Recorder:
    """Frames every ``1 / fps`` simulated seconds into an MP4 (imageio + ffmpeg) or an animated GIF
    (Pillow, for a ``.gif`` path); without imageio, PNG keyframes after each step instead."""

    def __init__(self, model, path: str | Path, config: ExecConfig):
        os.environ.setdefault("MUJOCO_GL", "osmesa")
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
        from mjx_reorient.world.render import RenderError

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        w = min(int(config.video_size[0]), int(model.vis.global_.offwidth))
        h = min(int(config.video_size[1]), int(model.vis.global_.offheight))
        try:
            self.renderer = mujoco.Renderer(model, height=h, width=w)
        except Exception as e:  # no GL: one clear line
            raise RenderError(
                f"cannot render video with MUJOCO_GL={os.environ['MUJOCO_GL']} ({type(e).__name__}: {e}); "
                "install libosmesa6 and set MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa before importing mujoco"
            ) from None
        self.camera = (
            "overview"
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "overview") >= 0
            else -1
        )
        self.writer = None
        self.gif: list | None = None
        self.frames_dir: Path | None = None
        if self.path.suffix.lower() == ".gif":
            self.gif = []
        else:
            try:
                import imageio.v2 as imageio

                self.writer = imageio.get_writer(str(self.path), fps=config.video_fps)
            except Exception:  # imageio or its ffmpeg backend missing: PNG keyframes instead
                self.frames_dir = self.path.with_suffix("") if self.path.suffix else self.path
                self.frames_dir.mkdir(parents=True, exist_ok=True)
        self.fps = config.video_fps
        self.period = 1.0 / config.video_fps
        self.next_t = 0.0
        self.n_key = 0

    @property
    def output(self) -> str:
        return str(self.frames_dir if self.frames_dir is not None else self.path)

    def _render(self, data) -> np.ndarray:
        self.renderer.update_scene(data, camera=self.camera)
        return np.asarray(self.renderer.render())

    def tick(self, data) -> None:
        if self.frames_dir is None and data.time >= self.next_t:
            frame = self._render(data)
            if self.writer is not None:
                self.writer.append_data(frame)
            else:
                self.gif.append(frame)
            self.next_t += self.period

    def keyframe(self, data, label: str) -> None:
        if self.frames_dir is not None:
            from PIL import Image

            Image.fromarray(self._render(data)).save(
                self.frames_dir / f"{self.n_key:03d}_{label}.png"
            )
            self.n_key += 1

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self.gif:
            from PIL import Image

            imgs = [Image.fromarray(f) for f in self.gif]
            imgs[0].save(
                self.path,
                save_all=True,
                append_images=imgs[1:],
                duration=int(round(1000 / self.fps)),
                loop=0,
            )
        self.renderer.close()


class _Runner:
    """One physics run: the scene, the actuator ids and the contact/drop monitors."""

    def __init__(self, problem: Problem, config: ExecConfig, video):
        from mjx_reorient.world.scene import Scene

        self.cfg = config
        self.problem = problem
        self.scene = Scene(problem)
        m = self.model = self.scene.model
        if config.timestep is not None:
            m.opt.timestep = config.timestep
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
        fingers = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b)
            for b in ("left_finger", "right_finger")
        ]
        pads = [int(g) for g in self.scene.robot_geoms if m.geom_bodyid[g] in fingers]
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
        joints = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot.ARM_JOINTS]
        self.arm_dof = np.array([m.jnt_dofadr[j] for j in joints])
        fj = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot.FINGER_JOINTS]
        self.finger_dof = np.array([m.jnt_dofadr[j] for j in fj])
        self.tcp = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)
        self.is_robot = np.zeros(m.ngeom, dtype=bool)
        self.is_robot[self.scene.robot_geoms] = True
        self.is_obstacle = np.zeros(m.ngeom, dtype=bool)
        self.is_obstacle[self.scene.table_geom] = True
        self.is_obstacle[self.scene.clutter_geoms] = True
        self.oq = self.scene.object_qpos
        self.obj_body = self.scene.object_body

        d.qpos[:] = self.scene.data.qpos
        d.ctrl[self.arm_act] = d.qpos[self.scene.arm_qpos]
        d.ctrl[self.finger_act] = robot.FINGER_MAX
        mujoco.mj_forward(m, d)

        self.hit_time: float | None = None
        self.hit_geoms: tuple[str, str] | None = None
        self.drop_time: float | None = None
        self.grasp_rel: np.ndarray | None = None  # object origin in the tcp frame while held
        self.release_z: float | None = None  # object z at the last release
        self.max_track = 0.0
        self.recorder = _Recorder(m, video, config) if video is not None else None

    # -- monitors -----------------------------------------------------------------------------

    def object_in_tcp(self) -> np.ndarray:
        """Position (3,) of the object's origin in the tcp frame, in [m] (from the last kinematics
        pass, so tcp and object are of the same instant)."""
        d = self.data
        r = d.site_xmat[self.tcp].reshape(3, 3)
        return r.T @ (d.xpos[self.obj_body] - d.site_xpos[self.tcp])

    def object_pose(self) -> np.ndarray:
        return self.data.qpos[self.oq : self.oq + 7].copy()

    def step(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_step(m, d)
        if self.hit_time is None and d.ncon:
            g = d.contact.geom[: d.ncon]
            dist = d.contact.dist[: d.ncon]
            bad = (
                (self.is_robot[g[:, 0]] & self.is_obstacle[g[:, 1]])
                | (self.is_robot[g[:, 1]] & self.is_obstacle[g[:, 0]])
            ) & (dist <= 0)
            if bad.any():
                a, b = (int(x) for x in g[int(np.argmax(bad))])
                if not self.is_robot[a]:
                    a, b = b, a
                self.hit_time = float(d.time)
                self.hit_geoms = (m.geom(a).name or f"geom {a}", m.geom(b).name or f"geom {b}")
        if self.drop_time is None:
            if self.grasp_rel is not None:
                if np.linalg.norm(self.object_in_tcp() - self.grasp_rel) > self.cfg.slip_tol:
                    self.drop_time = float(d.time)
            elif (
                self.release_z is not None
                and d.qpos[self.oq + 2] < self.release_z - self.cfg.fall_tol
            ):
                self.drop_time = float(d.time)
        if self.recorder is not None:
            self.recorder.tick(d)

    def run_for(self, seconds: float) -> None:
        for _ in range(int(round(seconds / self.dt))):
            self.step()

    # -- steps --------------------------------------------------------------------------------

    def move(self, q: np.ndarray) -> bool:
        """Track waypoints (N, 7); True if the arm converged on the last one."""
        d, cfg = self.data, self.cfg
        arm = self.scene.arm_qpos
        prev = d.ctrl[self.arm_act].copy()
        for target in q:
            dur = float(np.abs(target - prev).max()) / cfg.max_joint_speed
            n = max(1, int(math.ceil(dur / self.dt - 1e-9)))
            for k in range(1, n + 1):
                d.ctrl[self.arm_act] = prev + (target - prev) * (k / n)
                self.step()
                self.max_track = max(
                    self.max_track, float(np.abs(d.qpos[arm] - d.ctrl[self.arm_act]).max())
                )
            prev = target
        for _ in range(int(round(cfg.converge_timeout / self.dt))):
            if (
                np.abs(d.qpos[arm] - q[-1]).max() < cfg.converge_tol
                and np.abs(d.qvel[self.arm_dof]).max() < cfg.converge_vel
            ):
                return True
            self.step()
        return bool(np.abs(d.qpos[arm] - q[-1]).max() < cfg.converge_tol)

    def grasp(self, width: float) -> None:
        d, cfg = self.data, self.cfg
        start = float(d.ctrl[self.finger_act])
        target = max(0.0, width / 2 - cfg.grasp_squeeze)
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
        self.grasp_rel = self.object_in_tcp()
        self.release_z = None

    def release(self, width: float | None) -> None:
        self.grasp_rel = None
        self.release_z = float(self.data.qpos[self.oq + 2])
        opening = robot.MAX_OPENING if width is None else float(width)
        self.data.ctrl[self.finger_act] = min(max(opening / 2, 0.0), robot.FINGER_MAX)
        self.run_for(self.cfg.release_time)


def execute_plan(
    plan: Plan, problem: Problem, config: ExecConfig = ExecConfig(), video: str | Path | None = None
) -> ExecResult:
    """Run a plan in MuJoCo physics and measure where the object ends up.

    Each ``move`` has the arm's position actuators follow the waypoints, time-parameterised at
    ``config.max_joint_speed`` (targets interpolated linearly), then waits until the arm
    converges; a ``grasp`` ramps the ``fingers`` target to ``width / 2 - grasp_squeeze`` and waits
    until the fingers stop; a ``release`` opens them (fully, unless the step gives a width) and
    waits ``release_time``. The object is held by contact friction only.

    Success iff the object ends within ``config.pos_tol`` (1 cm) and ``config.rot_tol``
    (10 deg) of the goal pose, after ``final_settle`` seconds, and no robot geom ever touched the
    table or clutter.

    Args:
        plan: the plan (``no_solution`` plans fail at once).
        problem: the problem it solves.
        config: settings.
        video: optional output path. ``*.gif``: an animated GIF (Pillow) of frames every
            ``1 / video_fps`` simulated seconds; otherwise an MP4 when ``imageio`` with ffmpeg is
            installed, else a folder (the path without its suffix) of PNG keyframes: the start,
            one after each step, the end. Rendering needs ``MUJOCO_GL`` set before ``mujoco``
            is imported (osmesa on CPU machines).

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
        )
    run = _Runner(problem, config, video)
    unconverged: list[int] = []
    try:
        if run.recorder is not None:
            run.recorder.keyframe(run.data, "start")
        run.run_for(config.start_settle)
        for i, step in enumerate(plan.steps):
            _do_step(run, i, step, unconverged)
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
    reasons = []
    if hit:
        reasons.append(
            f"robot geom '{run.hit_geoms[0]}' touched '{run.hit_geoms[1]}' at t = {run.hit_time:.3f} s"
        )
    if run.drop_time is not None:
        reasons.append(f"the object was dropped at t = {run.drop_time:.3f} s")
    if not at_goal:
        reasons.append(
            f"the object ended {dp * 1000:.1f} mm / {math.degrees(dr):.1f} deg from the goal "
            f"(tolerance {config.pos_tol * 1000:.0f} mm / {math.degrees(config.rot_tol):.0f} deg)"
        )
    success = at_goal and not hit
    return ExecResult(
        success=success,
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
        video=run.recorder.output if run.recorder is not None else None,
    )


def _do_step(run: _Runner, i: int, step: Step, unconverged: list[int]) -> None:
    if step.kind == "move":
        if not run.move(step.q):
            unconverged.append(i)
    elif step.kind == "grasp":
        run.grasp(float(step.width))
    else:
        run.release(step.width)
