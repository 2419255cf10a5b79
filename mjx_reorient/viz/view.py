"""An interactive 3D page of a plan in the browser, served on localhost by viser.

:class:`PlanView` turns the scene's visual geoms (the Panda's primitives, the table, clutter and the
object's meshes) into viser meshes, one node per body, and replays the plan kinematically
(:func:`mjx_reorient.viz.render.replay`) into a timeline of body poses. A slider scrubs the timeline
(a play checkbox runs it), the goal pose is a green ghost, the plan's reorientation poses are
amber ghosts, and the candidate poses the solver ranked (``plan.stats["candidates"]``: a list of
``{"pose": [7], "q": Q-value}``, written by the anytime solver when it has an RPP) are ghosts
coloured by Q-value with a label each; a plan without them shows none.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from mjx_reorient.errors import InvalidConfig, InvalidPlan

__all__ = ["PlanView", "Frames", "collect_frames", "geom_mesh", "candidates_of"]

_VISIBLE_GROUPS = (0, 1, 2)
"""MuJoCo's default visible geom groups (the Panda's visual primitives are group 2, collision
hulls of meshes with a visual geom group 3)."""


@dataclass
class Frames:
    """A plan's kinematic timeline."""

    times: np.ndarray
    """Time in [s] of each frame, shape (F,)."""
    xpos: np.ndarray
    """Body positions in [m], shape (F, nbody, 3)."""
    xquat: np.ndarray
    """Body orientations (w-first quaternions), shape (F, nbody, 4)."""
    keys: dict[int, str] = field(default_factory=dict)
    """Frame index -> label of the key frames (``start``, ``stepNN_grasp``, ..., ``end``)."""
    steps: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    """Index of the plan step each frame belongs to (-1 before the first), shape (F,)."""


class _Collector:
    """The recorder interface of :func:`~mjx_reorient.viz.render.replay`, keeping body poses."""

    def __init__(self, fps: float):
        self.period = 1.0 / fps
        self.next_t = 0.0
        self.times, self.xpos, self.xquat, self.steps = [], [], [], []
        self.keys: dict[int, str] = {}
        self.step = -1

    def tick(self, data) -> None:
        if data.time + 1e-9 < self.next_t:
            return
        self.times.append(float(data.time))
        self.xpos.append(np.array(data.xpos))
        self.xquat.append(np.array(data.xquat))
        self.steps.append(self.step)
        self.next_t += self.period

    def keyframe(self, data, label: str) -> None:
        self.next_t = 0.0  # the key frame's state is always kept
        self.tick(data)
        self.keys[len(self.times) - 1] = label
        if label.startswith("step"):
            self.step = int(label[4:6]) + 1
        self.next_t = float(data.time) + self.period


def collect_frames(plan, problem, scene, fps: float = 10.0) -> Frames:
    """The plan's kinematic replay sampled at ``fps`` frames per second of plan time."""
    from mjx_reorient.viz.render import RenderConfig, replay

    cfg = RenderConfig(fps=fps)
    col = _Collector(fps)
    replay(plan, problem, scene, col, cfg)
    return Frames(
        times=np.asarray(col.times),
        xpos=np.stack(col.xpos),
        xquat=np.stack(col.xquat),
        keys=col.keys,
        steps=np.asarray(col.steps, int),
    )


def geom_mesh(model, g: int):
    """Geom ``g`` as a ``trimesh.Trimesh`` in its body's frame, or None (planes, hfields)."""
    import trimesh

    t = int(model.geom_type[g])
    s = model.geom_size[g]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2 * s)
    elif t == G.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=s[0])
    elif t == G.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(s)
    elif t == G.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(height=2 * s[1], radius=s[0], count=[16, 16])
    elif t == G.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(radius=s[0], height=2 * s[1], sections=24)
    elif t == G.mjGEOM_MESH:
        k = int(model.geom_dataid[g])
        va, vn = int(model.mesh_vertadr[k]), int(model.mesh_vertnum[k])
        fa, fn = int(model.mesh_faceadr[k]), int(model.mesh_facenum[k])
        mesh = trimesh.Trimesh(
            model.mesh_vert[va : va + vn].copy(),
            model.mesh_face[fa : fa + fn].copy(),
            process=False,
        )
    else:
        return None
    T = np.eye(4)
    mujoco.mju_quat2Mat(T[:3, :3].reshape(-1), model.geom_quat[g])
    T[:3, :3] = T[:3, :3].reshape(3, 3)
    T[:3, 3] = model.geom_pos[g]
    mesh.apply_transform(T)
    return mesh


def _rgb(model, g: int) -> tuple[tuple[int, int, int], float]:
    m = int(model.geom_matid[g])
    rgba = model.mat_rgba[m] if m >= 0 else model.geom_rgba[g]
    return tuple(int(round(255 * c)) for c in rgba[:3]), float(rgba[3])


def candidates_of(plan) -> list[dict]:
    """The candidate poses a plan carries (``stats["candidates"]``), each ``{"pose": (7,),
    "q": float, "index": row, "goal": bool}`` (the last row is the goal itself: the direct
    sequence), best Q first; empty when absent. Malformed entries raise InvalidPlan."""
    raw = plan.stats.get("candidates") if isinstance(plan.stats, dict) else None
    if not raw:
        return []
    if not isinstance(raw, list):
        raise InvalidPlan(
            f'stats["candidates"] must be a list of {{pose, q}}, got {type(raw).__name__}'
        )
    out = []
    for i, c in enumerate(raw):
        try:
            pose = np.asarray(c["pose"], float).reshape(7)
            q = float(c["q"]) if c.get("q") is not None else float("nan")
        except (KeyError, TypeError, ValueError):
            raise InvalidPlan(
                f'stats["candidates"][{i}]: expected {{"pose": [7 numbers], "q": number}}'
            ) from None
        out.append({"pose": pose, "q": q, "index": i, "goal": i == len(raw) - 1})
    return sorted(out, key=lambda c: -c["q"] if math.isfinite(c["q"]) else math.inf)


class PlanView:
    """The plan's 3D page: scene meshes, timeline, ghosts and candidates.

    Args:
        plan, problem, scene: as :func:`~mjx_reorient.motion.plan.load_plan_scene` returns them.
        fps: timeline frames per second of plan time.
    """

    def __init__(self, plan, problem, scene, fps: float = 10.0):
        if not (math.isfinite(fps) and 0 < fps <= 60):
            raise InvalidConfig(f"--fps must be in (0, 60], got {fps!r}")
        if plan.status != "solved" or not plan.steps:
            raise InvalidPlan(
                f"nothing to view: the plan has status {plan.status} ({plan.reason or 'no steps'})"
            )
        self.plan, self.problem, self.scene = plan, problem, scene
        self.model = scene.model
        self.frames = collect_frames(plan, problem, scene, fps)
        self.candidates = candidates_of(plan)
        self.server = None
        self._bodies: dict[int, object] = {}
        self._stop = threading.Event()

    # -- the scene ----------------------------------------------------------------------------

    def _body_geoms(self) -> dict[int, list[int]]:
        m = self.model
        out: dict[int, list[int]] = {}
        for g in range(m.ngeom):
            if int(m.geom_group[g]) in _VISIBLE_GROUPS and _rgb(m, g)[1] > 0:
                out.setdefault(int(m.geom_bodyid[g]), []).append(g)
        return out

    def _object_meshes(self):
        m, body = self.model, self.scene.object_body
        return [mm for g in self._body_geoms().get(body, []) if (mm := geom_mesh(m, g)) is not None]

    def _ghost(self, name: str, pose, color, opacity: float) -> None:
        for k, mesh in enumerate(self._object_meshes()):
            self.server.scene.add_mesh_simple(
                f"{name}/m{k}",
                np.asarray(mesh.vertices, np.float32),
                np.asarray(mesh.faces, np.uint32),
                color=color,
                opacity=opacity,
                position=tuple(pose[:3]),
                wxyz=tuple(pose[3:]),
                cast_shadow=False,
            )

    def _build(self) -> None:
        sv, m = self.server, self.model
        sv.gui.configure_theme(dark_mode=True, show_share_button=False)
        sv.scene.set_up_direction("+z")
        sv.initial_camera.position = (1.35, -0.95, 0.95)
        sv.initial_camera.look_at = (0.45, 0.0, float(self.problem.table.height))
        fr = self.frames
        for b, geoms in self._body_geoms().items():
            # posed at frame 0 from the start, so the page is right before any update arrives
            frame = sv.scene.add_frame(
                f"/body{b}",
                show_axes=False,
                position=tuple(fr.xpos[0, b]),
                wxyz=tuple(fr.xquat[0, b]),
            )
            self._bodies[b] = frame
            for g in geoms:
                mesh = geom_mesh(m, g)
                if mesh is None:
                    continue
                rgb, alpha = _rgb(m, g)
                sv.scene.add_mesh_simple(
                    f"/body{b}/g{g}",
                    np.asarray(mesh.vertices, np.float32),
                    np.asarray(mesh.faces, np.uint32),
                    color=rgb,
                    opacity=None if alpha >= 1 else alpha,
                    flat_shading=int(m.geom_type[g]) == mujoco.mjtGeom.mjGEOM_BOX,
                )
        self._ghost("/goal", self.problem.goal_pose, (50, 215, 80), 0.4)
        for i, p in enumerate(self.plan.reorientation_poses):
            self._ghost(f"/reorientation{i}", p, (255, 190, 40), 0.35)
        self._add_timeline()
        self._add_candidates()
        self.show(0)

    def _add_candidates(self) -> None:
        if not self.candidates:
            return
        import matplotlib

        qs = np.array([c["q"] for c in self.candidates])
        fin = qs[np.isfinite(qs)]
        lo, hi = (float(fin.min()), float(fin.max())) if len(fin) else (0.0, 1.0)
        cmap = matplotlib.colormaps["viridis"]
        self.server.scene.add_frame("/candidates", show_axes=False)
        nodes = []
        rows = ["| rank | candidate | Q |", "|---|---|---|"]
        for rank, c in enumerate(self.candidates):
            u = (c["q"] - lo) / (hi - lo) if hi > lo and math.isfinite(c["q"]) else 0.5
            color = tuple(int(255 * v) for v in cmap(u)[:3])
            name = f"/candidates/c{c['index']}"
            nodes.append(self.server.scene.add_frame(name, show_axes=False))
            self._ghost(name, c["pose"], color, 0.3)
            # candidates often share a spot (one placement, many orientations): labels stacked
            self.server.scene.add_label(
                f"{name}/label",
                f"#{rank + 1}{' (goal)' if c['goal'] else ''} Q {c['q']:.2f}",
                position=tuple(c["pose"][:3] + [0, 0, 0.06 + 0.04 * rank]),
            )
            rows.append(f"| {rank + 1} | {'goal' if c['goal'] else c['index']} | {c['q']:.3f} |")
        gui = self.server.gui
        with gui.add_folder(f"Candidates ({len(self.candidates)}, best Q first)"):
            show_all = gui.add_checkbox("show all", True)
            pick = gui.add_slider("rank", 1, len(self.candidates), 1, 1)
            gui.add_markdown("\n".join(rows))

        def update(_event) -> None:
            for rank, node in enumerate(nodes):
                node.visible = bool(show_all.value) or rank + 1 == int(pick.value)

        show_all.on_update(update)
        pick.on_update(update)

    def _add_timeline(self) -> None:
        gui, fr = self.server.gui, self.frames
        n = len(fr.times)
        plan = self.plan
        gui.add_markdown(
            f"**{plan.solver or 'plan'}**: cost {plan.cost if plan.cost is not None else float('nan'):.1f}, "
            f"{len(plan.steps)} steps, {len(plan.reorientation_poses)} reorientation pose(s), "
            f"{fr.times[-1]:.1f} s"
        )
        self.slider = gui.add_slider(
            "frame", 0, n - 1, 1, 0, marks=tuple((k, "") for k in sorted(fr.keys))
        )
        self.info = gui.add_markdown("")
        self.playing = gui.add_checkbox("play", False)

        @self.slider.on_update
        def _(_event) -> None:
            self.show(int(self.slider.value))

    def show(self, i: int) -> None:
        """Pose every body as in frame ``i`` of the timeline."""
        fr = self.frames
        i = int(min(max(i, 0), len(fr.times) - 1))
        with self.server.atomic():
            for b, frame in self._bodies.items():
                frame.position = tuple(fr.xpos[i, b])
                frame.wxyz = tuple(fr.xquat[i, b])
        s = int(fr.steps[i])
        what = (
            "start"
            if s < 0
            else f"step {s}: {self.plan.steps[min(s, len(self.plan.steps) - 1)].kind}"
        )
        key = fr.keys.get(i)
        self.info.content = f"t = {fr.times[i]:.2f} s, {what}" + (
            f" (key frame {key})" if key else ""
        )

    # -- serving ------------------------------------------------------------------------------

    def serve(self, host: str = "127.0.0.1", port: int = 8080):
        """Start the viser server (in its own threads) and build the page; returns the server."""
        import viser

        try:
            self.server = viser.ViserServer(host=host, port=port, verbose=False)
        except OSError as e:
            raise InvalidConfig(f"cannot serve on {host}:{port}: {e}") from None
        self._build()
        return self.server

    def wait(self, seconds: float = 0.0) -> None:
        """Run the play loop until ``seconds`` have passed (0: until interrupted)."""
        t_end = time.monotonic() + seconds if seconds > 0 else math.inf
        dt = float(np.median(np.diff(self.frames.times))) if len(self.frames.times) > 1 else 0.1
        while time.monotonic() < t_end and not self._stop.is_set():
            if self.playing.value:
                i = (int(self.slider.value) + 1) % len(self.frames.times)
                self.slider.value = i
                self.show(i)
                time.sleep(dt)
            else:
                time.sleep(0.05)
