"""Whether two compiled scenes have the same collision geometry (:func:`scene_mismatch`): how a
plan's stored scene MJCF is held against the scene of its problem
(:func:`~mjx_reorient.motion.plan.load_plan_scene`)."""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["scene_mismatch"]

# Tolerances in [m] and quaternion units. A mesh geom's frame is its principal inertia frame,
# which MuJoCo recomputes from the vertices that the scene file prints at 6 to 8 digits: read back,
# near-equal principal moments may swap axes (the frame turns by 90 deg, the mesh with it). So a
# mesh geom is compared by its vertices in its body's frame, not by its frame and size.
_SCENE_FIELDS = (
    ("geom_type", 0.0),
    ("geom_bodyid", 0.0),
    ("geom_dataid", 0.0),
    ("geom_contype", 0.0),
    ("geom_conaffinity", 0.0),
    ("geom_size", 1e-5),
    ("geom_pos", 1e-5),
    ("geom_quat", 1e-5),
    ("body_parentid", 0.0),
    ("body_pos", 1e-5),
    ("body_quat", 1e-5),
    ("qpos0", 1e-5),
    ("mesh_vertnum", 0.0),
)
_MESH_FRAME_FIELDS = ("geom_size", "geom_pos", "geom_quat")
_MESH_VERT_TOL = 1e-4
"""[m] between a mesh geom's vertices in its body frame in the two models."""


def _mesh_vertices(m: mujoco.MjModel, g: int) -> np.ndarray:
    """(V, 3) vertices of mesh geom ``g`` in its body's frame [m]."""
    d = int(m.geom_dataid[g])
    v = m.mesh_vert[m.mesh_vertadr[d] : m.mesh_vertadr[d] + m.mesh_vertnum[d]]
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, m.geom_quat[g])
    return v @ rot.reshape(3, 3).T + m.geom_pos[g]


def scene_mismatch(a: mujoco.MjModel, b: mujoco.MjModel) -> str | None:
    """Why two scene models differ in their collision geometry, or None if they agree.

    Compares the geom and body names, the fields of :data:`_SCENE_FIELDS` (types, sizes,
    poses, the initial ``qpos``), each within its tolerance, and every mesh geom's vertices in
    its body's frame.
    """
    for what, n_a, n_b in (("geoms", a.ngeom, b.ngeom), ("bodies", a.nbody, b.nbody)):
        if n_a != n_b:
            return f"{n_a} {what} against {n_b}"
    for i in range(a.ngeom):
        if a.geom(i).name != b.geom(i).name:
            return f"geom {i} is {a.geom(i).name!r}, expected {b.geom(i).name!r}"
    for i in range(a.nbody):
        if a.body(i).name != b.body(i).name:
            return f"body {i} is {a.body(i).name!r}, expected {b.body(i).name!r}"
    is_mesh = np.asarray(a.geom_type) == mujoco.mjtGeom.mjGEOM_MESH
    for name, tol in _SCENE_FIELDS:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        if x.shape != y.shape:
            return f"{name} has shape {x.shape}, expected {y.shape}"
        if x.size == 0:
            continue
        err = np.abs(x.astype(float) - y.astype(float)).reshape(len(x), -1).max(axis=1)
        if name in _MESH_FRAME_FIELDS:
            err[is_mesh[: len(err)]] = 0.0  # compared by their vertices below
        bad = np.flatnonzero(err > tol)
        if len(bad):
            i = int(bad[0])
            owner = ""
            if name.startswith("geom_"):
                owner = f" of geom {a.geom(i).name or i!r}"
            elif name.startswith("body_"):
                owner = f" of body {a.body(i).name or i!r}"
            return f"{name}{owner} differs by {err[i]:.3g}"
    for g in np.flatnonzero(is_mesh):
        err = float(np.abs(_mesh_vertices(a, int(g)) - _mesh_vertices(b, int(g))).max())
        if err > _MESH_VERT_TOL:
            return f"vertices of mesh geom {a.geom(int(g)).name or int(g)!r} differ by {err:.3g} m"
    return None
