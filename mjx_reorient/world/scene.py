"""MuJoCo scenes of a problem: the Panda at the origin, the table, clutter and the target object.

Host-side setup happens once in :class:`Scene`: the ``MjSpec`` is assembled, compiled to an
``MjModel``, and names are resolved to integer ids, so later stages (collision checking, planning,
MJX label generation) see only arrays. The target object is a free body named ``object``; clutter
bodies are static (welded to the world) and named ``clutter_<i>``; the table box geom is ``table``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np

from mjx_reorient.geometry import pose_to_matrix
from mjx_reorient.world import objects as objlib
from mjx_reorient.world import robot
from mjx_reorient.world.problem import Problem, Table

__all__ = ["Scene", "build_spec", "write_scene_xml", "scene_point_cloud", "OBJECT_BODY"]

OBJECT_BODY = "object"
TABLE_GEOM = "table"


def _add_table(spec: mujoco.MjSpec, table: Table) -> None:
    spec.worldbody.add_geom(
        name=TABLE_GEOM,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[table.half_size[0], table.half_size[1], table.thickness / 2],
        pos=[table.center[0], table.center[1], table.height - table.thickness / 2],
        rgba=[0.62, 0.5, 0.38, 1.0],
        friction=[1.0, 0.005, 0.0001],
    )


def build_spec(problem: Problem, object_pose: np.ndarray | None = None) -> mujoco.MjSpec:
    """Assemble the scene's ``MjSpec``: robot, table, clutter and the object at ``object_pose``.

    Args:
        problem: the problem to build.
        object_pose: (7,) pose of the free object; defaults to the problem's start pose.
    """
    spec = robot.load_spec()
    spec.modelname = "mjx_reorient_scene"
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    for key in list(spec.keys):
        spec.delete(key)
    spec.worldbody.add_light(pos=[0.4, 0.0, 2.0], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    spec.worldbody.add_camera(
        name="overview", pos=[1.55, -1.05, 1.05], xyaxes=[0.56, 0.83, 0.0, -0.38, 0.26, 0.89]
    )
    _add_table(spec, problem.table)
    for i, c in enumerate(problem.clutter):
        name = f"clutter_{i}"
        if c.half_size is not None:
            body = spec.worldbody.add_body(name=name, pos=c.pose[:3], quat=c.pose[3:])
            body.add_geom(
                name=f"{name}_box",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=list(c.half_size),
                rgba=[0.35, 0.45, 0.6, 1.0],
            )
        else:
            objlib.add_object_to_spec(
                spec, c.obj, name, c.pose, free=False, rgba=[0.35, 0.45, 0.6, 1.0]
            )
    pose = problem.start_pose if object_pose is None else object_pose
    objlib.add_object_to_spec(
        spec, problem.obj, OBJECT_BODY, pose, free=True, rgba=[0.85, 0.3, 0.2, 1.0]
    )
    return spec


class Scene:
    """A compiled scene with its ids resolved.

    Attributes:
        problem: the problem this scene was built from.
        spec: the ``MjSpec`` it was compiled from.
        model: the compiled ``MjModel``.
        data: an ``MjData`` reset to the start state (robot at ``robot_q``, fingers open).
        arm_qpos: (7,) qpos addresses of joint1..joint7.
        finger_qpos: (2,) qpos addresses of the finger joints.
        object_qpos: first of the object's 7 free-joint qpos addresses.
        object_body: body id of ``object``.
        object_geoms: geom ids of the object's collision geoms.
        clutter_geoms: geom ids of the clutter's collision geoms.
        table_geom: geom id of the table.
        robot_geoms: geom ids of the robot's collision geoms.
    """

    def __init__(self, problem: Problem, object_pose: np.ndarray | None = None):
        self.problem = problem
        self.spec = build_spec(problem, object_pose)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.arm_qpos = robot.arm_qpos_ids(m)
        self.finger_qpos = robot.finger_qpos_ids(m)
        self.object_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, OBJECT_BODY)
        jnt = m.body_jntadr[self.object_body]
        self.object_qpos = int(m.jnt_qposadr[jnt])
        self.object_dof = int(m.jnt_dofadr[jnt])
        self.table_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, TABLE_GEOM)
        collides = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        bodies = m.geom_bodyid
        self.object_geoms = np.nonzero(collides & (bodies == self.object_body))[0]
        clutter_bodies = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"clutter_{i}")
            for i in range(len(problem.clutter))
        ]
        self.clutter_geoms = np.nonzero(collides & np.isin(bodies, clutter_bodies))[0]
        self.robot_geoms = np.asarray(robot.robot_collision_geoms(m), dtype=int)
        self.reset()

    def reset(
        self, robot_q: np.ndarray | None = None, object_pose: np.ndarray | None = None
    ) -> None:
        """Put the robot at ``robot_q`` (default the problem's), fingers open, object at its pose."""
        d = self.data
        mujoco.mj_resetData(self.model, d)
        q = self.problem.robot_q if robot_q is None else robot_q
        if q is None:
            q = robot.HOME_Q
        d.qpos[self.arm_qpos] = q
        d.qpos[self.finger_qpos] = robot.FINGER_MAX
        if object_pose is not None:
            d.qpos[self.object_qpos : self.object_qpos + 7] = object_pose
        d.ctrl[:] = 0.0
        mujoco.mj_forward(self.model, d)

    @cached_property
    def mjx_model(self):
        """The scene on MJX (``mjx.put_model``), built on first use."""
        from mujoco import mjx

        return mjx.put_model(self.model)

    def object_pose(self) -> np.ndarray:
        """(7,) current pose of the free object from ``data.qpos``."""
        return self.data.qpos[self.object_qpos : self.object_qpos + 7].copy()


def _write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def write_scene_xml(problem: Problem, out: str | Path) -> Path:
    """Write the complete MJCF of a problem, with its meshes as OBJ files in ``<stem>_assets/``.

    The file loads in any MuJoCo tool (``python -m mujoco.viewer --mjcf=...``, ``simulate``).
    Returns the path of the XML file.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    xml = build_spec(problem).to_xml()
    root = ET.fromstring(xml)
    assets_dir = out.parent / f"{out.stem}_assets"
    assets_dir.mkdir(exist_ok=True)
    for mesh in root.iter("mesh"):
        if "vertex" not in mesh.attrib:
            continue
        v = np.array(mesh.attrib.pop("vertex").split(), dtype=float).reshape(-1, 3)
        f = np.array(mesh.attrib.pop("face").split(), dtype=int).reshape(-1, 3)
        fname = f"{mesh.attrib['name']}.obj"
        _write_obj(assets_dir / fname, v, f)
        mesh.set("file", f"{assets_dir.name}/{fname}")
    compiler = root.find("compiler")
    if compiler is None:
        compiler = ET.SubElement(root, "compiler")
        root.remove(compiler)
        root.insert(0, compiler)
    compiler.set("meshdir", ".")
    ET.indent(root)
    out.write_text(ET.tostring(root, encoding="unicode") + "\n")
    return out


def scene_point_cloud(
    obj: objlib.ObjectModel,
    pose: np.ndarray,
    table: Table | None = None,
    n_object: int = 1024,
    n_table: int = 512,
    window: float = 0.15,
    seed: int = 0,
) -> np.ndarray:
    """The paper's scene cloud: the object posed on the table plus table points around it.

    Args:
        obj: the object.
        pose: (7,) object pose.
        table: the table (its top height and extent clip the table points); default :class:`Table()`.
        n_object: number of points on the object's surface.
        n_table: number of points on the table top within ``window`` [m] of the object's centre.
        window: half width in [m] of the square of table points.
        seed: seed of the surface and table sampling.

    Returns:
        (n_object + n_table, 3) float32 points in the world frame, in [m].
    """
    import trimesh

    table = table or Table()
    rng = np.random.default_rng(seed)
    pts, _ = trimesh.sample.sample_surface(obj.mesh, n_object, seed=int(rng.integers(2**31)))
    t = pose_to_matrix(pose)
    pts = np.asarray(pts) @ t[:3, :3].T + t[:3, 3]
    centre = pts[:, :2].mean(0)
    lo = np.maximum(centre - window, np.asarray(table.center) - table.half_size)
    hi = np.minimum(centre + window, np.asarray(table.center) + table.half_size)
    xy = rng.uniform(lo, hi, size=(n_table, 2))
    tab = np.column_stack([xy, np.full(n_table, table.height)])
    return np.concatenate([pts, tab]).astype(np.float32)
