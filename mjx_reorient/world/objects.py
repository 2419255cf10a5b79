"""Objects to reorient: the object model, user meshes, and their MuJoCo bodies.

An :class:`ObjectModel` holds the true surface (``mesh``) and convex collision pieces (``hulls``,
each with at most :data:`MAX_HULL_VERTICES` vertices so MJX can collide them) in the object's own
frame, in metres. The procedural library lives in :mod:`mjx_reorient.world.library`. User meshes (:func:`load_mesh_object`) keep their own frame (a pose in a problem file is the
pose of the mesh's frame after scaling); their collision pieces come from a convex decomposition
(:mod:`mjx_reorient.world.decomposition`, cached on disk), so cavities, rims and
handles stay free space. Every piece lies inside the convex hull of the true surface, so the lowest
point of the object in any orientation is a vertex of the true surface (``support``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import mujoco
import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from mjx_reorient.errors import InvalidMesh
from mjx_reorient.geometry import check_pose, matrix_to_quat
from mjx_reorient.world.decomposition import DEFAULT as DEFAULT_DECOMPOSITION
from mjx_reorient.world.decomposition import (
    DecompositionConfig,
    decompose,
    farthest_points,
    inscribed_hull,
)

__all__ = [
    "MAX_HULL_VERTICES",
    "ObjectModel",
    "load_mesh_object",
    "max_mesh_bytes",
    "reduce_hull",
    "add_object_to_spec",
]

MAX_HULL_VERTICES = 64
"""Most vertices of one convex collision piece (MJX's ``maxhullvert`` limit)."""

DENSITY = 650.0
"""Household density in [kg/m^3] used to turn a volume into a mass."""

MASS_RANGE = (0.03, 0.6)
"""Masses in [kg] are clipped to this range so the Panda can lift every object."""

MAX_VISUAL_FACES = 5000
"""Meshes with more faces are coarsened (vertex clustering) before becoming a visual geom."""

MAX_MESH_MB = 200.0
"""Mesh files larger than this many MB (10^6 bytes) are refused before reading; the environment
variable ``MJX_REORIENT_MAX_MESH_MB`` overrides it."""


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """A rigid object: true surface, convex collision pieces and mass properties.

    All geometry is in the object's frame, in [m].
    """

    name: str
    """Identifier, e.g. ``"mug_03"`` or a mesh file's stem."""
    mesh: trimesh.Trimesh
    """The visual / true surface."""
    hulls: tuple[trimesh.Trimesh, ...]
    """Convex collision pieces, each with <= 64 vertices and positive volume."""
    mass: float
    """Mass in [kg]."""
    com: np.ndarray
    """Centre of mass, shape (3,), [m]."""
    inertia: np.ndarray
    """Inertia tensor about ``com`` in object-frame axes, shape (3, 3), [kg m^2]."""
    category: str = "mesh"
    """Shape family (``"box"``, ``"mug"``, ...) or ``"mesh"`` for user files."""
    support: np.ndarray = field(default=None)  # type: ignore[assignment]
    """Vertices of the convex hull of the true surface (``mesh``), shape (V, 3): the lowest point
    of the object in any orientation is one of them (collision pieces lie inside this hull)."""

    @property
    def bounds(self) -> np.ndarray:
        """Axis-aligned bounds of the true surface, shape (2, 3), [m]."""
        return np.stack([self.support.min(axis=0), self.support.max(axis=0)])

    @property
    def extents(self) -> np.ndarray:
        """Axis-aligned box size, shape (3,), [m]."""
        b = self.bounds
        return b[1] - b[0]

    @property
    def hull_vertices(self) -> np.ndarray:
        """All collision-piece vertices stacked, shape (N, 3), [m]."""
        return np.concatenate([np.asarray(h.vertices) for h in self.hulls])


# ---------------------------------------------------------------------------------------------
# Convex pieces


def convex_piece(points: np.ndarray) -> trimesh.Trimesh:
    """Convex hull of points as a watertight, outward-oriented mesh."""
    hull = trimesh.convex.convex_hull(np.asarray(points, dtype=float))
    return trimesh.Trimesh(vertices=hull.vertices, faces=hull.faces, process=True)


def reduce_hull(points: np.ndarray, max_vertices: int = MAX_HULL_VERTICES) -> trimesh.Trimesh:
    """A convex piece with at most ``max_vertices`` vertices that covers ``points``.

    Takes the hull of a farthest-point subset of the hull vertices, then scales it about its
    centroid just enough that every input point is inside (conservative collision geometry).

    Args:
        points: shape (N, 3), [m].
        max_vertices: vertex budget of the result.
    """
    hull = convex_piece(points)
    if len(hull.vertices) <= max_vertices:
        return hull
    verts = np.asarray(hull.vertices)
    k = max_vertices
    while True:
        piece = convex_piece(verts[farthest_points(verts, k)])
        if len(piece.vertices) <= max_vertices:
            break
        k -= 4
    centre = piece.centroid
    normals = np.asarray(piece.face_normals)
    offsets = np.einsum("ij,ij->i", normals, piece.triangles_center) - normals @ centre
    reach = (verts - centre) @ normals.T / np.maximum(offsets, 1e-12)
    scale = max(1.0, float(reach.max()))
    return convex_piece((np.asarray(piece.vertices) - centre) * scale + centre)


def mass_properties(pieces, density: float):
    """Volume [m^3], centre of mass (3,) and inertia about it (3, 3) of disjoint convex pieces."""
    vols = np.array([p.volume for p in pieces])
    coms = np.array([p.center_mass for p in pieces])
    volume = float(vols.sum())
    com = (vols[:, None] * coms).sum(axis=0) / volume
    inertia = np.zeros((3, 3))
    for p, v, c in zip(pieces, vols, coms, strict=True):
        d = c - com
        # trimesh's moment_inertia is for unit density about the piece's own centre of mass.
        inertia += density * (
            np.asarray(p.moment_inertia) + v * (d @ d * np.eye(3) - np.outer(d, d))
        )
    return volume, com, inertia


def finish_object(
    name, category, mesh, hulls, com, inertia_per_density, volume, support=None
) -> ObjectModel:
    mass = float(np.clip(DENSITY * volume, *MASS_RANGE))
    inertia = inertia_per_density * (mass / volume)
    if support is None:
        support = np.asarray(convex_piece(np.asarray(mesh.vertices)).vertices)
    for h in hulls:
        h.vertices.flags.writeable = False
    return ObjectModel(
        name=name,
        mesh=mesh,
        hulls=tuple(hulls),
        mass=mass,
        com=np.asarray(com, dtype=float),
        inertia=inertia,
        category=category,
        support=support,
    )


# ---------------------------------------------------------------------------------------------
# User meshes


_MESH_FORMATS = ("obj", "stl", "ply", "off", "glb", "gltf")


def max_mesh_bytes() -> int:
    """Largest mesh file in bytes that :func:`load_mesh_object` reads (see :data:`MAX_MESH_MB`)."""
    env = os.environ.get("MJX_REORIENT_MAX_MESH_MB")
    if env is None:
        return int(MAX_MESH_MB * 1e6)
    try:
        mb = float(env)
    except ValueError:
        mb = float("nan")
    if not (np.isfinite(mb) and mb > 0):
        raise InvalidMesh(f"MJX_REORIENT_MAX_MESH_MB must be a positive number, got {env!r}")
    return int(mb * 1e6)


def _check_file(path: str, max_bytes: int | None) -> None:
    """Refuse a missing path, a directory, an unknown format or an oversized file before reading."""
    if os.path.isdir(path):
        raise InvalidMesh(f"{path}: is a directory, not a mesh file")
    if not os.path.exists(path):
        raise InvalidMesh(f"{path}: mesh file not found")
    if not os.path.isfile(path):
        raise InvalidMesh(f"{path}: not a regular file")
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in _MESH_FORMATS:
        raise InvalidMesh(
            f"{path}: unsupported mesh format {ext or '(no extension)'!r}; "
            f"valid: {', '.join(_MESH_FORMATS)}"
        )
    limit = max_mesh_bytes() if max_bytes is None else int(max_bytes)
    size = os.stat(path).st_size
    if size > limit:
        raise InvalidMesh(
            f"{path}: file is {size / 1e6:.1f} MB, over the {limit / 1e6:.0f} MB limit "
            "(MJX_REORIENT_MAX_MESH_MB raises it)"
        )
    if size == 0:
        raise InvalidMesh(f"{path}: file is empty")


def _read_mesh(path: str) -> trimesh.Trimesh:
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    attempts = [{"skip_materials": True}, {}] if ext == "obj" else [{}]
    last = None
    for kwargs in attempts:
        try:
            with np.errstate(all="ignore"):
                loaded = trimesh.load(path, force="mesh", process=False, **kwargs)
            break
        except Exception as exc:  # noqa: BLE001 - trimesh raises many kinds on bad files
            last = exc
    else:
        why = str(last).splitlines()[0][:200] if str(last) else type(last).__name__
        raise InvalidMesh(f"{path}: cannot parse the {ext.upper()} file ({why})")
    if isinstance(loaded, trimesh.Scene):  # force='mesh' normally merges; be safe
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        loaded = trimesh.util.concatenate(geoms) if geoms else trimesh.Trimesh()
    if not isinstance(loaded, trimesh.Trimesh):
        raise InvalidMesh(f"{path}: file holds no triangle mesh (got {type(loaded).__name__})")
    return loaded


def _single_hull(hull_vertices: np.ndarray) -> list[trimesh.Trimesh]:
    pts = inscribed_hull(hull_vertices, MAX_HULL_VERTICES)
    if pts is None:
        raise InvalidMesh("mesh has zero volume (flat or degenerate: all points coplanar?)")
    return [convex_piece(pts)]


def load_mesh_object(
    path,
    scale: float = 1.0,
    name: str | None = None,
    decomposition: DecompositionConfig | None = DEFAULT_DECOMPOSITION,
    max_bytes: int | None = None,
) -> ObjectModel:
    """Load a user's OBJ / STL / PLY / OFF / GLB as an object, keeping the file's frame.

    Args:
        path: mesh file; OBJ materials and textures are ignored (missing ones are fine).
        scale: uniform factor applied to the vertices (e.g. 0.001 for a file in mm).
        name: object name; defaults to the file's stem.
        decomposition: settings of the convex decomposition that gives the collision
            pieces (cached on disk by mesh hash); None gives one convex hull instead.
        max_bytes: largest file size read; default :func:`max_mesh_bytes`.

    Every collision piece has at most 64 vertices and lies inside the convex hull of the true
    surface. Mass properties come from the mesh when it is a closed volume, else from the pieces.

    Raises:
        InvalidMesh: missing path, a directory, an unknown format, a file over the size limit
            (checked before reading), an unparseable file, no faces, NaN / infinite vertices,
            zero volume, or a scale that is not a positive finite number.
    """
    path = os.fspath(path)
    try:
        scale = float(scale)
    except (TypeError, ValueError):
        raise InvalidMesh(f"{path}: scale must be a positive number, got {scale!r}") from None
    if not np.isfinite(scale) or scale <= 0:
        raise InvalidMesh(f"{path}: scale must be a positive finite number, got {scale}")
    _check_file(path, max_bytes)
    raw = _read_mesh(path)
    verts = np.asarray(raw.vertices, dtype=float)
    faces = np.asarray(raw.faces)
    if len(faces) == 0 or len(verts) < 4:
        raise InvalidMesh(f"{path}: mesh has no faces (empty or unparseable file)")
    if not np.all(np.isfinite(verts)):
        raise InvalidMesh(f"{path}: mesh has NaN or infinite vertex coordinates")
    if faces.max() >= len(verts) or faces.min() < 0:
        raise InvalidMesh(f"{path}: faces index vertices that do not exist")
    mesh = trimesh.Trimesh(vertices=verts * scale, faces=faces, process=True)
    pts = np.asarray(mesh.vertices)
    extent = float(np.ptp(pts, axis=0).max())
    try:
        hull = ConvexHull(pts)  # once: qhull takes seconds on 10^5 points all on the hull
        hull_volume = float(hull.volume)
    except (QhullError, ValueError):  # flat / degenerate input
        hull, hull_volume = None, 0.0
    if extent <= 0 or hull_volume <= 1e-6 * extent**3:
        raise InvalidMesh(
            f"{path}: mesh has zero volume (flat or degenerate: all points coplanar?)"
        )
    try:
        if decomposition is None:
            pieces = _single_hull(hull.points[hull.vertices])
        else:
            pieces, _ = decompose(mesh, decomposition, hull=hull)
    except InvalidMesh as e:
        raise InvalidMesh(f"{path}: {e}") from None
    if mesh.is_watertight and mesh.is_volume and mesh.volume > 1e-6 * extent**3:
        volume, com = float(mesh.volume), np.asarray(mesh.center_mass)
        inertia = np.asarray(mesh.moment_inertia)  # unit density, about com
    else:
        volume, com, inertia = mass_properties(pieces, 1.0)
    stem = os.path.splitext(os.path.basename(path))[0]
    support = hull.points[hull.vertices]
    return finish_object(name or stem, "mesh", mesh, pieces, com, inertia, volume, support)


# ---------------------------------------------------------------------------------------------
# MuJoCo


def _coarsen(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
    """Vertex-clustering decimation for display: merge vertices on a grid until few faces remain."""
    verts, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    cells = 64
    while True:
        size = np.ptp(verts, axis=0).max() / cells
        keys = np.floor((verts - verts.min(axis=0)) / size).astype(np.int64)
        _, inv = np.unique(keys, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        f = inv[faces]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
        if len(f) <= max_faces or cells <= 8:
            break
        cells //= 2
    counts = np.bincount(inv)
    new_v = np.zeros((counts.size, 3))
    np.add.at(new_v, inv, verts)
    new_v /= np.maximum(counts, 1)[:, None]
    return trimesh.Trimesh(vertices=new_v, faces=f, process=True)


def add_object_to_spec(
    spec: mujoco.MjSpec,
    obj: ObjectModel,
    body_name: str,
    pose,
    free: bool = True,
    rgba=(0.8, 0.45, 0.2, 1.0),
    mesh_prefix: str | None = None,
    visual: bool = True,
    friction: float = 1.0,
) -> mujoco.MjsBody:
    """Add ``obj`` to ``spec.worldbody`` as body ``body_name`` at ``pose``.

    Args:
        spec: the scene being built.
        obj: the object.
        body_name: body name; the target object is conventionally ``"object"``.
        pose: (7,) ``[x, y, z, qw, qx, qy, qz]`` of the object frame in the world, [m].
        free: give the body a free joint (the target object); clutter is static (``False``).
        rgba: colour of the geoms.
        mesh_prefix: prefix of the mesh asset names (default ``body_name``); must be unique.
        visual: also add the true mesh as a non-colliding visual geom (group 2).
        friction: sliding friction coefficient of the collision geoms.

    One convex mesh asset and geom per collision piece (group 3 when a visual geom is added,
    colliding with everything, condim 4 for free bodies so grasps resist twisting). Free bodies
    get explicit mass and inertia from ``obj``. The result compiles with ``spec.compile()`` and
    passes ``mujoco.mjx.put_model`` (no cylinders).
    """
    p = check_pose(pose, f"pose of {body_name!r}")
    prefix = mesh_prefix or body_name
    body = spec.worldbody.add_body(name=body_name, pos=p[:3], quat=p[3:])
    if free:
        body.add_freejoint(name=f"{body_name}_free")
        body.explicitinertial = True
        body.mass = obj.mass
        evals, evecs = np.linalg.eigh(obj.inertia)
        if np.linalg.det(evecs) < 0:
            evecs[:, 0] = -evecs[:, 0]
        body.ipos = obj.com
        body.iquat = matrix_to_quat(evecs)
        body.inertia = np.maximum(evals, 1e-9)
    for k, hull in enumerate(obj.hulls):
        mname = f"{prefix}_hull{k}"
        m = spec.add_mesh(name=mname)
        m.uservert = np.asarray(hull.vertices, dtype=float).reshape(-1).tolist()
        m.userface = np.asarray(hull.faces, dtype=int).reshape(-1).tolist()
        m.maxhullvert = MAX_HULL_VERTICES
        m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
        g = body.add_geom(
            name=f"{body_name}_col{k}",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mname,
            rgba=rgba,
            group=3 if visual else 0,
            contype=1,
            conaffinity=1,
            condim=4 if free else 3,
        )
        g.friction = [friction, 0.005, 0.0001]
    if visual:
        vis = obj.mesh
        if len(vis.faces) > MAX_VISUAL_FACES:
            vis = _coarsen(vis, MAX_VISUAL_FACES)
        mname = f"{prefix}_visual"
        m = spec.add_mesh(name=mname)
        m.uservert = np.asarray(vis.vertices, dtype=float).reshape(-1).tolist()
        m.userface = np.asarray(vis.faces, dtype=int).reshape(-1).tolist()
        m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
        body.add_geom(
            name=f"{body_name}_visual",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mname,
            rgba=rgba,
            group=2,
            contype=0,
            conaffinity=0,
            mass=0.0,
            density=0.0,
        )
    return body
