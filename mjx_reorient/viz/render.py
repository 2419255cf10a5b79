"""Videos and key-frame strips of plans with MuJoCo's offscreen renderer.

:class:`PlanRecorder` renders a scene's state every ``1 / fps`` seconds of (simulated or replayed)
time into an MP4 (H.264 through ``imageio-ffmpeg``'s own ffmpeg binary) and collects key frames
(start, each grasp, each release, the end) into a PNG strip. Every frame shows the goal pose as a
ghost (a semi-transparent copy of the object's visual geoms, added to the rendered scene only, so
the model and its collisions are untouched) and is taken by a free camera that follows the hand
(its look-at point low-pass filtered), close enough to see the fingers close.

It has the recorder interface of :func:`mjx_reorient.motion.execution.execute_plan`
(``tick(data)``, ``keyframe(data, label)``, ``close()``, ``output``), so the same recorder films a
physics run (pass it as ``video``) or :func:`replay`, the plan's kinematic replay.

Rendering needs ``MUJOCO_GL`` (``osmesa`` on CPU machines, with ``PYOPENGL_PLATFORM=osmesa``) set
before ``mujoco`` is imported; the CLI does that.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import pose_to_matrix
from mjx_reorient.world import robot
from mjx_reorient.world.render import RenderError

__all__ = ["RenderConfig", "PlanRecorder", "replay", "render_plan", "STRIP_KINDS"]

STRIP_KINDS = ("start", "grasp", "release", "end")
"""The key frames a strip shows: the start, after each grasp, after each release, the end."""


@dataclass(frozen=True)
class RenderConfig:
    """Settings of :class:`PlanRecorder` and :func:`replay`."""

    width: int = 640
    """Frame width in pixels (even: H.264's yuv420p needs it)."""
    height: int = 480
    """Frame height in pixels (even)."""
    fps: float = 30.0
    """Frames per second of (simulated or replayed) time."""
    distance: float = 0.7
    """Camera distance in [m] from its look-at point."""
    azimuth: float = 120.0
    """Camera azimuth in [deg] (MuJoCo's convention: 90 looks along +y)."""
    elevation: float = -22.0
    """Camera elevation in [deg] (negative: looking down)."""
    follow_time: float = 0.4
    """Time constant in [s] of the look-at point's low-pass filter toward the midpoint of the
    hand's tcp and the object (0: rigid)."""
    ghost_rgba: tuple[float, float, float, float] = (0.2, 0.85, 0.3, 0.35)
    """Colour and opacity of the goal-pose ghost."""
    joint_speed: float = 1.0
    """Replay: fastest arm joint's speed in [rad/s] along each move (as physics execution)."""
    finger_time: float = 0.4
    """Replay: duration in [s] of a grasp's closing and of a release's opening."""
    pause_time: float = 0.2
    """Replay: still time in [s] at the start and at the end."""
    video_shadows: bool = False
    """Shadows and reflections in video frames (on this 2-core CPU with OSMesa they make a
    640 x 480 frame about 10 times slower: 0.7 s against 0.08 s under load)."""
    strip_shadows: bool = True
    """Shadows and reflections in the strip's key frames."""
    strip_height: int = 240
    """Height in pixels of each key frame in the strip."""
    max_frames: int = 20000
    """Refuse to write more frames than this (a runaway replay); about 11 min at 30 fps."""

    def __post_init__(self):
        for name in ("width", "height"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 16 <= v <= 4096 and v % 2 == 0):
                raise InvalidConfig(
                    f"RenderConfig.{name} must be an even number of pixels in [16, 4096], got {v!r}"
                )
        for name in ("fps", "distance", "joint_speed", "finger_time"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidConfig(f"RenderConfig.{name} must be a positive number, got {v!r}")
        for name in ("follow_time", "pause_time"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidConfig(f"RenderConfig.{name} must be a number >= 0, got {v!r}")
        if not (8 <= self.strip_height <= 2048):
            raise InvalidConfig(
                f"RenderConfig.strip_height must be in [8, 2048], got {self.strip_height!r}"
            )
        if len(self.ghost_rgba) != 4 or not all(0 <= c <= 1 for c in self.ghost_rgba):
            raise InvalidConfig(
                f"RenderConfig.ghost_rgba must be 4 numbers in [0, 1], got {self.ghost_rgba!r}"
            )


def _make_renderer(model, width: int, height: int) -> mujoco.Renderer:
    if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
        raise InvalidConfig(
            f"frames of {width} x {height} exceed the model's offscreen buffer "
            f"({model.vis.global_.offwidth} x {model.vis.global_.offheight})"
        )
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as e:  # no GL library or context: one line for the user
        raise RenderError(
            f"cannot create an OpenGL context with MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} "
            f"({type(e).__name__}: {e}); install libosmesa6 and set MUJOCO_GL=osmesa "
            "PYOPENGL_PLATFORM=osmesa before mujoco is imported (or MUJOCO_GL=egl on a GPU)"
        ) from None


class PlanRecorder:
    """Film a scene's state into an MP4 and a key-frame strip.

    Args:
        scene: the problem's :class:`~mjx_reorient.world.scene.Scene` (its model renders the
            frames; a physics run's copied model has the same geometry).
        goal_pose: (7,) the object's goal pose, drawn as a ghost; None for none.
        video: output ``.mp4`` path, or None for no video.
        strip: output ``.png`` path of the key-frame strip, or None.
        config: settings.
    """

    def __init__(
        self, scene, goal_pose, video=None, strip=None, config: RenderConfig = RenderConfig()
    ):
        if video is None and strip is None:
            raise InvalidConfig("PlanRecorder needs a video path, a strip path or both")
        self.cfg = config
        self.scene = scene
        self.model = scene.model
        self.video = Path(video) if video is not None else None
        self.strip = Path(strip) if strip is not None else None
        if self.video is not None and self.video.suffix.lower() != ".mp4":
            raise InvalidConfig(
                f"video {self.video}: only .mp4 is written (got {self.video.suffix!r})"
            )
        if self.strip is not None and self.strip.suffix.lower() != ".png":
            raise InvalidConfig(
                f"strip {self.strip}: the strip is a .png (got {self.strip.suffix!r})"
            )
        self.goal_T = None if goal_pose is None else pose_to_matrix(np.asarray(goal_pose, float))
        self.renderer = _make_renderer(self.model, config.width, config.height)
        self.tcp = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.distance = config.distance
        self.cam.azimuth = config.azimuth
        self.cam.elevation = config.elevation
        self.lookat: np.ndarray | None = None
        self.last_t: float | None = None
        self.next_t = 0.0
        self.n_frames = 0
        self.keys: list[tuple[str, np.ndarray]] = []
        self._writer = None
        self._closed = False
        if self.video is not None:
            self._open_video()

    def _open_video(self) -> None:
        try:
            import imageio_ffmpeg
        except ImportError:
            raise RenderError(
                "MP4 encoding needs imageio-ffmpeg (pip install imageio-ffmpeg==0.8.2)"
            ) from None
        self.video.parent.mkdir(parents=True, exist_ok=True)
        self._writer = imageio_ffmpeg.write_frames(
            str(self.video),
            (self.cfg.width, self.cfg.height),
            fps=self.cfg.fps,
            codec="libx264",
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            macro_block_size=1,
            quality=7,
            ffmpeg_log_level="error",
        )
        self._writer.send(None)  # start the generator (it launches ffmpeg)

    @property
    def output(self) -> str:
        """The video path (or the strip's when there is no video)."""
        return str(self.video if self.video is not None else self.strip)

    # -- frames ---------------------------------------------------------------------------------

    def _follow(self, data) -> None:
        # between the fingers and the object: both in view as the hand approaches, the grasp
        # at the centre when they meet
        target = 0.5 * (data.site_xpos[self.tcp] + data.xpos[self.scene.object_body])
        t = float(data.time)
        if self.lookat is None or self.cfg.follow_time == 0:
            self.lookat = target
        else:
            dt = max(0.0, t - (self.last_t if self.last_t is not None else t))
            a = 1.0 - math.exp(-dt / self.cfg.follow_time)
            self.lookat = self.lookat + a * (target - self.lookat)
        self.last_t = t
        self.cam.lookat[:] = self.lookat

    def _add_ghost(self, data) -> None:
        if self.goal_T is None:
            return
        scn = self.renderer.scene
        body = self.scene.object_body
        obj_T = np.eye(4)
        obj_T[:3, :3] = data.xmat[body].reshape(3, 3)
        obj_T[:3, 3] = data.xpos[body]
        to_goal = self.goal_T @ np.linalg.inv(obj_T)
        n = scn.ngeom
        for i in range(n):
            g = scn.geoms[i]
            if g.objtype != mujoco.mjtObj.mjOBJ_GEOM or self.model.geom_bodyid[g.objid] != body:
                continue
            if scn.ngeom >= scn.maxgeom:
                break
            geom_T = np.eye(4)
            geom_T[:3, :3] = np.asarray(g.mat).reshape(3, 3)
            geom_T[:3, 3] = g.pos
            ghost_T = to_goal @ geom_T
            dst = scn.geoms[scn.ngeom]
            mujoco.mjv_initGeom(
                dst,
                int(g.type),
                np.asarray(g.size, float),
                ghost_T[:3, 3],
                np.ascontiguousarray(ghost_T[:3, :3]).reshape(-1),
                np.asarray(self.cfg.ghost_rgba, np.float32),
            )
            dst.dataid = g.dataid
            dst.category = mujoco.mjtCatBit.mjCAT_DECOR
            scn.ngeom += 1

    def render(self, data, shadows: bool = False) -> np.ndarray:
        """One frame (H, W, 3) uint8 of ``data``'s state (after ``mj_forward`` or kinematics)."""
        self._follow(data)
        self.renderer.update_scene(data, camera=self.cam)
        flags = self.renderer.scene.flags
        for f in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
            flags[f] = int(shadows)
        self._add_ghost(data)
        return np.asarray(self.renderer.render())

    def tick(self, data) -> None:
        """Render a video frame when ``data.time`` has reached the next frame time."""
        if self._writer is None:
            self._follow(data)  # the camera still moves, so key frames see what a video would
            return
        if data.time + 1e-9 < self.next_t:
            return
        if self.n_frames >= self.cfg.max_frames:
            raise InvalidConfig(f"more than RenderConfig.max_frames = {self.cfg.max_frames} frames")
        self._writer.send(np.ascontiguousarray(self.render(data, self.cfg.video_shadows)))
        self.n_frames += 1
        self.next_t += 1.0 / self.cfg.fps

    def keyframe(self, data, label: str) -> None:
        """Keep a key frame for the strip when ``label`` is one of :data:`STRIP_KINDS`
        (``"start"``, ``"end"``, or a step label ending in ``_grasp`` / ``_release``)."""
        kind = label.rsplit("_", 1)[-1]
        if self.strip is None or kind not in STRIP_KINDS:
            return
        self.keys.append((label, self.render(data, self.cfg.strip_shadows)))

    def close(self) -> None:
        """Finish the video and write the strip (once; later calls do nothing)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._writer is not None:
                self._writer.close()
                self._writer = None
            if self.strip is not None and self.keys:
                write_strip(self.keys, self.strip, self.cfg.strip_height)
        finally:
            self.renderer.close()


def write_strip(keys: list[tuple[str, np.ndarray]], path: Path, height: int) -> Path:
    """Key frames side by side, each ``height`` pixels high with its label, as one PNG."""
    from PIL import Image, ImageDraw

    tiles = []
    for label, frame in keys:
        img = Image.fromarray(frame)
        w = max(1, round(img.width * height / img.height))
        img = img.resize((w, height), Image.LANCZOS)
        ImageDraw.Draw(img).text((6, 4), label, fill=(255, 255, 255))
        tiles.append(img)
    gap = 4
    strip = Image.new(
        "RGB", (sum(t.width for t in tiles) + gap * (len(tiles) - 1), height), "white"
    )
    x = 0
    for t in tiles:
        strip.paste(t, (x, 0))
        x += t.width + gap
    path.parent.mkdir(parents=True, exist_ok=True)
    strip.save(path)
    return path


def _tcp_T(data, site: int) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = data.site_xmat[site].reshape(3, 3)
    t[:3, 3] = data.site_xpos[site]
    return t


def replay(plan, problem, scene, recorder, config: RenderConfig = RenderConfig()) -> float:
    """The plan's kinematic replay, filmed by ``recorder`` (its ``close`` is left to the caller):
    a :class:`PlanRecorder` or any object with ``tick(data)`` and ``keyframe(data, label)``.

    Moves follow their waypoints by straight lines in joint space, timed so that the fastest
    joint moves at ``config.joint_speed``; a carried object moves rigidly with the ``tcp`` (its
    transform fixed at the grasp, as :func:`~mjx_reorient.motion.check.check_plan` does); a grasp
    closes the fingers to ``width / 2`` and a release opens them over ``config.finger_time``.

    Returns:
        The replay's duration in [s].
    """
    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    q = np.asarray(problem.robot_q if problem.robot_q is not None else robot.HOME_Q, float)
    finger = robot.FINGER_MAX
    obj_T = pose_to_matrix(np.asarray(problem.start_pose, float))
    grasp_T: np.ndarray | None = None
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)
    dt = 1.0 / config.fps
    t = 0.0

    def pose(qa, f):
        nonlocal obj_T
        d.qpos[scene.arm_qpos] = qa
        d.qpos[scene.finger_qpos] = f
        if grasp_T is not None:
            mujoco.mj_kinematics(m, d)
            obj_T = _tcp_T(d, site) @ grasp_T
        a = scene.object_qpos
        d.qpos[a : a + 3] = obj_T[:3, 3]
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(obj_T[:3, :3]).reshape(-1))
        d.qpos[a + 3 : a + 7] = quat
        d.time = t
        mujoco.mj_forward(m, d)

    def hold(seconds):
        nonlocal t
        for _ in range(max(1, int(round(seconds / dt)))):
            t += dt
            pose(q, finger)
            recorder.tick(d)

    pose(q, finger)
    recorder.tick(d)
    recorder.keyframe(d, "start")
    hold(config.pause_time)
    for i, step in enumerate(plan.steps):
        if step.kind == "move":
            # timed along the whole path (not per waypoint, so dense waypoints do not slow it)
            qs = np.vstack([q[None], step.q])
            seg = np.abs(np.diff(qs, axis=0)).max(axis=1) / config.joint_speed
            cum = np.concatenate([[0.0], np.cumsum(seg)])
            n = max(1, int(math.ceil(cum[-1] / dt - 1e-9)))
            for k in range(1, n + 1):
                s = cum[-1] * k / n
                j = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
                u = 1.0 if seg[j] <= 0 else min(1.0, (s - cum[j]) / seg[j])
                t += dt
                pose(qs[j] + (qs[j + 1] - qs[j]) * u, finger)
                recorder.tick(d)
            q = np.asarray(step.q[-1], float)
        else:
            goal_f = (
                float(step.width) / 2
                if step.kind == "grasp"
                else (robot.FINGER_MAX if step.width is None else float(step.width) / 2)
            )
            goal_f = min(max(goal_f, 0.0), robot.FINGER_MAX)
            if step.kind == "release":
                grasp_T = None
            start_f = finger
            n = max(1, int(round(config.finger_time / dt)))
            for k in range(1, n + 1):
                t += dt
                finger = start_f + (goal_f - start_f) * (k / n)
                pose(q, finger)
                recorder.tick(d)
            if step.kind == "grasp":
                grasp_T = np.linalg.inv(_tcp_T(d, site)) @ obj_T
        recorder.keyframe(d, f"step{i:02d}_{step.kind}")
    hold(config.pause_time)
    recorder.keyframe(d, "end")
    return t


@dataclass
class RenderResult:
    """What :func:`render_plan` wrote."""

    video: str | None
    """The MP4's path, or None."""
    strip: str | None
    """The key-frame strip's path, or None."""
    n_frames: int
    """Video frames written."""
    n_keyframes: int
    """Key frames in the strip."""
    duration_s: float
    """Filmed (replayed or simulated) time in [s]."""
    wall_s: float
    """Wall-clock time in [s], physics and rendering included."""
    execution: dict | None = None
    """With physics, :meth:`~mjx_reorient.motion.execution.ExecResult.to_dict`; else None."""


def render_plan(
    plan,
    problem,
    scene,
    video=None,
    strip=None,
    config: RenderConfig = RenderConfig(),
    physics: bool = False,
) -> RenderResult:
    """Film a solved plan: its kinematic replay, or its physics execution with ``physics``.

    Args:
        plan, problem, scene: as :func:`~mjx_reorient.motion.plan.load_plan_scene` returns them.
        video: ``.mp4`` output path, or None.
        strip: ``.png`` key-frame strip output path, or None.
        config: settings (with physics the video's time is simulated time).
        physics: run :func:`~mjx_reorient.motion.execution.execute_plan` instead of the replay.
    """
    import time

    from mjx_reorient.errors import InvalidPlan

    if plan.status != "solved" or not plan.steps:
        raise InvalidPlan(
            f"nothing to render: the plan has status {plan.status} ({plan.reason or 'no steps'})"
        )
    t0 = time.perf_counter()
    rec = PlanRecorder(scene, problem.goal_pose, video, strip, config)
    execution = None
    try:
        if physics:
            from mjx_reorient.motion.execution import ExecConfig, execute_plan

            res = execute_plan(
                plan, problem, ExecConfig(video_fps=config.fps), video=rec, scene=scene
            )
            execution = res.to_dict()
            duration = res.sim_time
        else:
            duration = replay(plan, problem, scene, rec, config)
    finally:
        rec.close()
    return RenderResult(
        video=str(rec.video) if rec.video is not None else None,
        strip=str(rec.strip) if rec.strip is not None and rec.keys else None,
        n_frames=rec.n_frames,
        n_keyframes=len(rec.keys),
        duration_s=float(duration),
        wall_s=time.perf_counter() - t0,
        execution=execution,
    )
