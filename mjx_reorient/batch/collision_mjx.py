"""Vectorized collision checking of Panda configurations on MJX: the kernel of batched planning.

The planning kernel (:func:`check_config`) takes the body poses from the robot's kinematic chain
written out in JAX (:func:`chain_kinematics`, MuJoCo's frames; ``mujoco.mjx.kinematics`` is the
``kinematics="mjx"`` option) and replaces MJX's contact pipeline (whose capsule-box test misses contacts, see LEADS.md) by simple,
conservative geometry built once on the host from a :class:`~mjx_reorient.world.scene.Scene`:

* robot capsules (and spheres) become chains of spheres whose union covers the capsule, at most
  ``capsule_tolerance`` [m] larger than it; robot boxes (hand, fingers, base) stay exact boxes;
* obstacles are exact: boxes (the table, box clutter) use the exact box signed distance and a full
  15-axis separating-axis test; convex meshes (clutter pieces, the object at rest) are polytopes
  given as supporting half-spaces ``n . x <= h(n)``: their face planes plus extra supporting planes
  whose normals interpolate across sharp edges and at vertices. ``max(n . x - h(n))`` is the exact
  signed distance inside and a lower bound outside, so the test never calls a penetrating
  configuration free, and the extra planes keep the bound within a few per cent near edges;
* a carried object is the same polytopes moved by the tcp pose; polytope-polytope and
  box-polytope tests use the face normals of both (no edge-edge axes: conservative);
* broad phase: each polytope also has a tight oriented bounding box; every robot element is tested
  against the boxes, and only the nearest pairs per configuration (:data:`NEAR_SPHERE_PAIRS`,
  :data:`NEAR_BOX_PAIRS`) against the planes (:func:`_refine`), the others keep the box bound.

Only the geom pairs MuJoCo C itself checks are tested (contype/conaffinity, ``<exclude>``, the
weld and parent-child filters; :func:`checked_geom_pairs`), so "free" means the same thing as in
``mujoco.mj_collision``. Every distance is a lower bound of the true one, minus ``padding``.

The second backend (:func:`mjx_contact_check`) runs MJX's own ``mjx.collision``; it is here to be
measured against the kernel, not to plan with. :class:`ReferenceChecker` is the MuJoCo C ground
truth of the same query (``mj_kinematics`` + ``mj_collision``), used by the tests and benchmarks.

Set ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`` before importing jax on a CPU (LEADS.md).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import trimesh
from flax import struct
from mujoco import mjx
from scipy.spatial import ConvexHull

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import check_pose, pose_to_matrix
from mjx_reorient.world import robot

__all__ = [
    "FAR",
    "HAND_BODIES",
    "SphereModel",
    "KernelSizes",
    "DEFAULT_SIZES",
    "ContactModel",
    "checked_geom_pairs",
    "capsule_spheres",
    "polytope_planes",
    "make_sphere_kernel",
    "set_object_pose",
    "ChainModel",
    "make_chain_model",
    "chain_kinematics",
    "check_config",
    "BatchChecker",
    "robot_contact_model",
    "make_contact_model",
    "mjx_contact_check",
    "ReferenceChecker",
    "Agreement",
    "agreement",
    "sample_configs",
    "boundary_configs",
    "CONFIG_KINDS",
]

FAR = 1.0e3
"""Distance in [m] reported for pairs that are not checked (and for an empty scene)."""

HAND_BODIES = ("hand", "left_finger", "right_finger")
"""Bodies that hold a carried object: never tested against it."""


# ---------------------------------------------------------------------------------------------
# Host-side geometry


def checked_geom_pairs(model: mujoco.MjModel) -> np.ndarray:
    """The geom pairs MuJoCo C's ``mj_collision`` tests, as ``(P, 2)`` ids with ``g1 < g2``.

    A pair is tested when its contype/conaffinity bits match, the geoms sit on different weld
    bodies, the bodies are not parent and child (unless ``mjDSBL_FILTERPARENT``; a body welded
    to the world is never filtered as a parent), and the body pair is not ``<exclude>``-ed;
    explicit ``<pair>`` elements are added. Broad-phase culling by bounding volumes is ignored.
    """
    g1, g2 = np.triu_indices(model.ngeom, 1)
    ct, ca = model.geom_contype, model.geom_conaffinity
    compat = ((ct[g1] & ca[g2]) | (ct[g2] & ca[g1])) != 0
    b1, b2 = model.geom_bodyid[g1], model.geom_bodyid[g2]
    weld = model.body_weldid
    w1, w2 = weld[b1], weld[b2]
    p1, p2 = weld[model.body_parentid[w1]], weld[model.body_parentid[w2]]
    filter_parent = not (model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    parent = filter_parent & (w1 != 0) & (w2 != 0) & ((w1 == p2) | (w2 == p1))
    lo, hi = np.minimum(b1, b2), np.maximum(b1, b2)
    excluded = np.isin((lo.astype(np.int64) << 16) + hi, np.asarray(model.exclude_signature))
    keep = compat & (w1 != w2) & ~parent & ~excluded
    pairs = np.stack([g1[keep], g2[keep]], axis=1)
    if model.npair:
        extra = np.sort(np.stack([model.pair_geom1, model.pair_geom2], axis=1), axis=1)
        pairs = np.unique(np.concatenate([pairs, extra]), axis=0)
    return pairs.astype(np.int64)


def capsule_spheres(
    radius: float, half_length: float, tolerance: float
) -> tuple[np.ndarray, float]:
    """Spheres on a capsule's axis whose union covers it, at most ``tolerance`` [m] larger.

    Args:
        radius: capsule radius [m].
        half_length: half length of the axis segment [m] (0 for a sphere).
        tolerance: largest excess radius [m] over the capsule, > 0.

    Returns:
        ``(z, r)``: centres along the local z axis, shape (n,), [m]; and their common radius [m].
        Neighbouring spheres of radius ``r = sqrt(radius^2 + (step/2)^2)`` meet on a circle of
        the capsule's radius, so the union covers the cylinder; the end spheres cover the caps.
    """
    if half_length <= 0:
        return np.zeros(1), float(radius)
    step = 2.0 * math.sqrt((radius + tolerance) ** 2 - radius**2)
    n = int(math.ceil(2.0 * half_length / step)) + 1
    z = np.linspace(-half_length, half_length, n)
    step = 2.0 * half_length / (n - 1)
    return z, float(math.sqrt(radius**2 + (step / 2.0) ** 2))


def _slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    angle = math.acos(float(np.clip(a @ b, -1.0, 1.0)))
    s = math.sin(angle)
    return (np.sin((1 - t) * angle)[:, None] * a + np.sin(t * angle)[:, None] * b) / s


def polytope_planes(points: np.ndarray, max_angle: float = math.radians(20.0)) -> np.ndarray:
    """Supporting half-spaces ``n . x <= h`` of the convex hull of ``points``.

    The face planes, plus planes whose unit normals interpolate across every edge whose faces
    meet at more than ``max_angle`` [rad], plus one per vertex along the mean of its faces'
    normals; every plane touches the hull (``h = max_v n . v``). ``max(n . x - h)`` over them
    is the exact signed distance inside the hull and a lower bound outside; near an interpolated
    edge it is at least ``cos(max_angle / 2)`` times the true distance.

    Args:
        points: (V, 3) points [m]; at least 4, not coplanar.
        max_angle: largest angle [rad] between neighbouring interpolated normals.

    Returns:
        (P, 4) rows ``[nx, ny, nz, h]``, unit normals, [m].

    Raises:
        InvalidConfig: if the points span no volume.
    """
    pts = np.asarray(points, dtype=float)
    try:
        hull = ConvexHull(pts)
    except Exception as e:  # noqa: BLE001 - qhull raises its own error types
        raise InvalidConfig(f"convex piece with {len(pts)} points spans no volume ({e})") from None
    normals = hull.equations[:, :3]
    dirs = [normals]
    for i, nbrs in enumerate(hull.neighbors):
        for j in nbrs:
            if j <= i:
                continue
            angle = math.acos(float(np.clip(normals[i] @ normals[j], -1.0, 1.0)))
            if angle > max_angle:
                k = int(math.ceil(angle / max_angle))
                dirs.append(_slerp(normals[i], normals[j], np.arange(1, k) / k))
    vert_dirs = np.zeros((len(pts), 3))
    for tri, n in zip(hull.simplices, normals, strict=True):
        vert_dirs[tri] += n
    used = np.unique(hull.simplices)
    dirs.append(vert_dirs[used])
    d = np.concatenate(dirs)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    d = np.unique(np.round(d, 9), axis=0)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    h = (d @ pts[hull.vertices].T).max(axis=1)
    return np.concatenate([d, h[:, None]], axis=1)


def _geom_frame(
    model: mujoco.MjModel, data: mujoco.MjData, g: int
) -> tuple[np.ndarray, np.ndarray]:
    return data.geom_xpos[g].copy(), data.geom_xmat[g].reshape(3, 3).copy()


def _geom_local(model: mujoco.MjModel, g: int) -> tuple[np.ndarray, np.ndarray]:
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[g])
    return model.geom_pos[g].copy(), rot.reshape(3, 3)


def _mesh_vertices(model: mujoco.MjModel, g: int) -> np.ndarray:
    """Vertices (V, 3) of mesh geom ``g`` in the geom's frame [m]."""
    mid = model.geom_dataid[g]
    adr, num = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
    return np.asarray(model.mesh_vert[adr : adr + num], dtype=float)


def _pad_polytopes(
    planes: list[np.ndarray],
    verts: list[np.ndarray],
    n: int | None,
    pmax: int | None,
    vmax: int | None,
    what: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stack polytopes into (N, Pmax, 4) planes, (N, Vmax, 3) vertices and an (N,) validity mask.

    Missing planes are ``[0, 0, 0, FAR]`` (value ``-FAR``, never the max); missing vertices repeat
    the first vertex (never change a min or max); missing polytopes are tiny and far away.
    """
    valid = [True] * len(planes)
    n_need = len(planes)
    n = max(n_need, 1) if n is None else n
    if n_need > n:
        raise InvalidConfig(f"{what}: {n_need} convex pieces exceed the padded size {n}")
    while len(planes) < n:
        p, v = _far_polytope()
        planes, verts, valid = planes + [p], verts + [v], valid + [False]
    p_need, v_need = max(len(p) for p in planes), max(len(v) for v in verts)
    pmax = p_need if pmax is None else pmax
    vmax = v_need if vmax is None else vmax
    if p_need > pmax or v_need > vmax:
        raise InvalidConfig(
            f"{what}: a piece with {p_need} planes / {v_need} vertices exceeds the padded size "
            f"{pmax} / {vmax}"
        )
    P = np.zeros((n, pmax, 4))
    P[:, :, 3] = FAR
    V = np.zeros((n, vmax, 3))
    for i, (p, v) in enumerate(zip(planes, verts, strict=True)):
        P[i, : len(p)] = p
        V[i] = v[0]
        V[i, : len(v)] = v
    return P, V, np.asarray(valid)


def bounding_boxes(verts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Oriented boxes bounding polytopes (N, V, 3): centres (N, 3), axes (N, 3, 3), halves (N, 3).

    Tight boxes (trimesh's minimum-volume oriented bounds) grown by 0.1 mm, so that the box's
    signed distance is a lower bound of the polytope's.
    """
    pos, rot, half = [], [], []
    for v in np.asarray(verts, dtype=float):
        v = np.unique(v, axis=0)
        try:
            to_box, extents = trimesh.bounds.oriented_bounds(v)
            T = np.linalg.inv(to_box)
            R, c, h = T[:3, :3], T[:3, 3], np.asarray(extents) / 2.0
        except Exception:  # noqa: BLE001 - degenerate stand-ins: an axis-aligned box
            lo, hi = v.min(axis=0), v.max(axis=0)
            R, c, h = np.eye(3), (lo + hi) / 2.0, (hi - lo) / 2.0
        # Guard against round-off: grow the box until every vertex is inside.
        local = (v - c) @ R
        h = np.maximum(h, np.abs(local).max(axis=0)) + 1e-4
        pos.append(c)
        rot.append(R)
        half.append(h)
    return np.array(pos), np.array(rot), np.array(half)


def _far_polytope() -> tuple[np.ndarray, np.ndarray]:
    """A tiny tetrahedron far away: stands in for an empty list (its pairs are masked off)."""
    v = np.array([[0, 0, 0], [1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 1e-3]]) + 10 * FAR
    return polytope_planes(v), v


# ---------------------------------------------------------------------------------------------
# Kinematics of a serial robot model, written out (the kernel's default; mjx.kinematics optional)


def _quat_mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=float))
    return m.reshape(3, 3)


@struct.dataclass
class ChainModel:
    """Forward kinematics of a model whose joints are hinges and slides (jittable, no MJX).

    The same frames as ``mj_kinematics`` (body = parent * body offset * joint motion), unrolled
    over the bodies, so XLA fuses the whole chain into a few kernels; :func:`chain_kinematics`.
    """

    parent: tuple[int, ...] = struct.field(pytree_node=False)
    """Parent body of each body (body 0 is the world)."""
    joint: tuple[tuple[int, int, int], ...] = struct.field(pytree_node=False)
    """Per body: (joint type or -1, qpos address, joint id) of its single joint."""
    body_pos: jax.Array = None
    """(nbody, 3) body offsets in the parent frame [m]."""
    body_rot: jax.Array = None
    """(nbody, 3, 3) body rotations in the parent frame."""
    jnt_axis: jax.Array = None
    """(njnt, 3) joint axes in the body frame."""
    jnt_pos: jax.Array = None
    """(njnt, 3) joint anchors in the body frame [m]."""
    site_body: jax.Array = None
    """(nsite,) int body of each site."""
    site_pos: jax.Array = None
    """(nsite, 3) site offsets [m]."""
    site_rot: jax.Array = None
    """(nsite, 3, 3) site rotations."""


def make_chain_model(model: mujoco.MjModel) -> ChainModel:
    """:class:`ChainModel` of ``model``.

    Raises:
        InvalidConfig: if a body has more than one joint or a joint is not a hinge or slide.
    """
    joint = []
    for b in range(model.nbody):
        n, adr = int(model.body_jntnum[b]), int(model.body_jntadr[b])
        if n > 1:
            raise InvalidConfig(f"body {model.body(b).name!r} has {n} joints; chains need <= 1")
        if n == 0:
            joint.append((-1, 0, 0))
            continue
        t = int(model.jnt_type[adr])
        if t not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise InvalidConfig(f"joint {model.joint(adr).name!r} is not a hinge or slide")
        joint.append((t, int(model.jnt_qposadr[adr]), adr))
    f32 = jnp.float32
    return ChainModel(
        parent=tuple(int(p) for p in model.body_parentid),
        joint=tuple(joint),
        body_pos=jnp.asarray(model.body_pos, f32),
        body_rot=jnp.asarray(np.array([_quat_mat(q) for q in model.body_quat]), f32),
        jnt_axis=jnp.asarray(model.jnt_axis, f32),
        jnt_pos=jnp.asarray(model.jnt_pos, f32),
        site_body=jnp.asarray(model.site_bodyid, jnp.int32),
        site_pos=jnp.asarray(model.site_pos, f32),
        site_rot=jnp.asarray(np.array([_quat_mat(q) for q in model.site_quat]), f32),
    )


def _axis_angle(axis: jax.Array, angle: jax.Array) -> jax.Array:
    """Rotation matrix (3, 3) about unit ``axis`` (3,) by ``angle`` [rad] (Rodrigues)."""
    x, y, z = axis[0], axis[1], axis[2]
    c, s = jnp.cos(angle), jnp.sin(angle)
    C = 1.0 - c
    return jnp.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def chain_kinematics(
    chain: ChainModel, qpos: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Body and site frames for ``qpos`` (nq,) (pure; jit and vmap it from outside).

    Returns:
        ``(xpos (nbody, 3), xmat (nbody, 3, 3), site_xpos (nsite, 3), site_xmat (nsite, 3, 3))``.
    """
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
    pos = [jnp.zeros(3, qpos.dtype)]
    rot = [jnp.eye(3, dtype=qpos.dtype)]
    for b in range(1, len(chain.parent)):
        pp, pr = pos[chain.parent[b]], rot[chain.parent[b]]
        p = pp + pr @ chain.body_pos[b]
        r = pr @ chain.body_rot[b]
        t, adr, j = chain.joint[b]
        if t == hinge:
            anchor = p + r @ chain.jnt_pos[j]
            r = r @ _axis_angle(chain.jnt_axis[j], qpos[adr])
            p = anchor - r @ chain.jnt_pos[j]
        elif t >= 0:  # slide
            p = p + r @ (chain.jnt_axis[j] * qpos[adr])
        pos.append(p)
        rot.append(r)
    xpos, xmat = jnp.stack(pos), jnp.stack(rot)
    sb = chain.site_body
    site_xpos = xpos[sb] + jnp.einsum("sij,sj->si", xmat[sb], chain.site_pos)
    site_xmat = jnp.einsum("sij,sjk->sik", xmat[sb], chain.site_rot)
    return xpos, xmat, site_xpos, site_xmat


# ---------------------------------------------------------------------------------------------
# The kernel's parameters


@dataclass(frozen=True)
class KernelSizes:
    """Padded array sizes of a :class:`SphereModel`; ``None`` = just what the scene needs.

    Kernels of different scenes built with the same sizes have the same array shapes, so one
    compiled function serves them all (no re-tracing when the problem changes).
    """

    n_boxes: int | None = None
    """Obstacle boxes (the table and box clutter)."""
    n_polytopes: int | None = None
    """Static obstacle convex pieces (mesh clutter)."""
    n_planes: int | None = None
    """Supporting planes per obstacle piece."""
    n_vertices: int | None = None
    """Vertices per obstacle piece."""
    n_object_pieces: int | None = None
    """Convex pieces of the object."""
    n_object_planes: int | None = None
    """Supporting planes per object piece."""
    n_object_vertices: int | None = None
    """Vertices per object piece."""

    @staticmethod
    def covering(kernels: Sequence[SphereModel]) -> KernelSizes:
        """The smallest sizes that fit every one of ``kernels`` (rebuild them with these)."""

        def most(f) -> int:
            return max(int(f(k)) for k in kernels)

        return KernelSizes(
            n_boxes=most(lambda k: k.obs_box_pos.shape[0]),
            n_polytopes=most(lambda k: k.obs_planes.shape[0]),
            n_planes=most(lambda k: k.obs_planes.shape[1]),
            n_vertices=most(lambda k: k.obs_verts.shape[1]),
            n_object_pieces=most(lambda k: k.obj_planes.shape[0]),
            n_object_planes=most(lambda k: k.obj_planes.shape[1]),
            n_object_vertices=most(lambda k: k.obj_verts.shape[1]),
        )


DEFAULT_SIZES = KernelSizes(
    n_boxes=8,
    n_polytopes=12,
    n_planes=256,
    n_vertices=64,
    n_object_pieces=4,
    n_object_planes=256,
    n_object_vertices=64,
)
"""Sizes that fit every library scene with up to 7 clutter items of up to 4 pieces in total
beyond the boxes; pass these to share one compiled kernel across problems."""


@struct.dataclass
class SphereModel:
    """Arrays of the planning kernel, built once on the host by :func:`make_sphere_kernel`.

    ``S`` robot spheres, ``K`` robot boxes, ``Ob`` obstacle boxes, ``Oh`` static obstacle polytopes
    (``Ph`` planes, ``Vh`` vertices each), ``H`` object pieces (``Pq`` planes, ``Vq`` vertices).
    Lengths in [m]. Masks say which pairs MuJoCo C checks; masked-off pairs never collide.
    """

    mjx_model: mjx.Model
    """The robot on MJX (``mjx.put_model``); only ``mjx.kinematics`` runs on it, and only when
    ``kinematics == "mjx"``."""
    chain: ChainModel
    """The same robot for :func:`chain_kinematics` (``kinematics == "chain"``)."""
    data0: mjx.Data
    """Template data (``mjx.make_data``) whose ``qpos`` each query overwrites."""
    qpos0: jax.Array
    """(nq,) qpos of the scene (object at rest where the scene put it)."""
    arm_qpos: jax.Array
    """(7,) int qpos addresses of joint1..joint7."""
    finger_qpos: jax.Array
    """(2,) int qpos addresses of the finger joints."""
    tcp_site: jax.Array
    """() int id of the ``tcp`` site (carried objects move with it)."""
    padding: jax.Array
    """() safety margin [m] subtracted from robot-obstacle and object distances (a pytree leaf:
    ``params.replace(padding=...)`` changes it without re-tracing)."""
    self_padding: jax.Array
    """() safety margin [m] subtracted from robot self-collision distances."""
    sph_body: jax.Array
    """(S,) int body of each robot sphere."""
    sph_local: jax.Array
    """(S, 3) sphere centres in their body frame [m]."""
    sph_radius: jax.Array
    """(S,) sphere radii [m] (covering, without padding)."""
    box_body: jax.Array
    """(K,) int body of each robot box."""
    box_local_pos: jax.Array
    """(K, 3) box centres in their body frame [m]."""
    box_local_rot: jax.Array
    """(K, 3, 3) box axes (columns) in their body frame."""
    box_half: jax.Array
    """(K, 3) box half extents [m]."""
    obs_box_pos: jax.Array
    """(Ob, 3) obstacle box centres in the world [m]."""
    obs_box_rot: jax.Array
    """(Ob, 3, 3) obstacle box axes (columns) in the world."""
    obs_box_half: jax.Array
    """(Ob, 3) obstacle box half extents [m]."""
    obs_box_is_table: jax.Array
    """(Ob,) bool: the table (skipped against a carried object when ``allow_table``)."""
    obs_planes: jax.Array
    """(Oh, Ph, 4) supporting planes ``[n, h]`` of static obstacle polytopes in the world."""
    obs_verts: jax.Array
    """(Oh, Vh, 3) vertices of static obstacle polytopes in the world [m]."""
    obj_planes: jax.Array
    """(H, Pq, 4) supporting planes of the object's pieces in the object frame."""
    obj_verts: jax.Array
    """(H, Vq, 3) vertices of the object's pieces in the object frame [m]."""
    obj_valid: jax.Array
    """(H,) bool: real object pieces (False for the stand-in of an object-less scene)."""
    obs_obb_pos: jax.Array
    """(Oh, 3) centres of boxes bounding the static obstacle polytopes, world [m] (broad phase)."""
    obs_obb_rot: jax.Array
    """(Oh, 3, 3) axes (columns) of those boxes in the world."""
    obs_obb_half: jax.Array
    """(Oh, 3) half extents of those boxes [m]."""
    obj_obb_pos: jax.Array
    """(H, 3) centres of boxes bounding the object's pieces, object frame [m]."""
    obj_obb_rot: jax.Array
    """(H, 3, 3) axes (columns) of those boxes in the object frame."""
    obj_obb_half: jax.Array
    """(H, 3) half extents of those boxes [m]."""
    object_T: jax.Array
    """(4, 4) pose of the object at rest in the world (:func:`set_object_pose` moves it)."""
    m_sph_box: jax.Array
    """(S, Ob) bool: sphere vs obstacle box checked."""
    m_sph_poly: jax.Array
    """(S, Oh) bool: sphere vs static obstacle polytope checked."""
    m_box_box: jax.Array
    """(K, Ob) bool: robot box vs obstacle box checked."""
    m_box_poly: jax.Array
    """(K, Oh) bool: robot box vs static obstacle polytope checked."""
    m_sph_obj: jax.Array
    """(S,) bool: sphere vs the object at rest checked."""
    m_box_obj: jax.Array
    """(K,) bool: robot box vs the object at rest checked."""
    m_sph_held: jax.Array
    """(S,) bool: sphere vs the carried object checked (arm links, not hand or fingers)."""
    m_box_held: jax.Array
    """(K,) bool: robot box vs the carried object checked."""
    m_held_box: jax.Array
    """(Ob,) bool: carried object vs obstacle box checked."""
    m_held_poly: jax.Array
    """(Oh,) bool: carried object vs static obstacle polytope checked."""
    cap_body: jax.Array
    """(C,) int body of each robot capsule (a sphere is a capsule of zero length)."""
    cap_local: jax.Array
    """(C, 2, 3) end points of each capsule's axis in its body frame [m]."""
    cap_radius: jax.Array
    """(C,) capsule radii [m]."""
    self_cc: jax.Array
    """(Ncc, 2) int capsule-capsule self-collision pairs (exact segment distance)."""
    self_sb: jax.Array
    """(Nsb, 2) int (sphere, robot box) self-collision pairs."""
    self_bb: jax.Array
    """(Nbb, 2) int robot box-box self-collision pairs."""
    self_valid: jax.Array
    """(3,) bool: whether each of the three pair lists (cc, sb, bb) is real (an empty list holds
    one dummy)."""
    kinematics: str = struct.field(pytree_node=False, default="chain")
    """Body poses from ``"chain"`` (:func:`chain_kinematics`, the default: about 10x faster on a
    CPU) or ``"mjx"`` (``mjx.kinematics``); both give MuJoCo's frames."""

    @property
    def n_spheres(self) -> int:
        """Number of robot spheres."""
        return int(self.sph_radius.shape[0])


def _robot_kinematics_model(scene) -> tuple[mujoco.MjModel, dict[int, int]]:
    """The robot-only model the kernel runs kinematics on, and scene body id -> its body id.

    Raises:
        InvalidConfig: if a robot body is missing or the scene's robot sits elsewhere.
    """
    kin = robot.load_model()
    m = scene.model
    mapping = {}
    for name in robot.ROBOT_BODIES:
        a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        b = mujoco.mj_name2id(kin, mujoco.mjtObj.mjOBJ_BODY, name)
        if a < 0 or b < 0:
            raise InvalidConfig(f"robot body {name!r} missing from the scene or robot model")
        mapping[a] = b
    # Same joint angles, same body poses: the scene's robot is the canonical one.
    q = 0.5 * (robot.JOINT_LOWER + robot.JOINT_UPPER) + 0.3
    ds, dk = mujoco.MjData(m), mujoco.MjData(kin)
    ds.qpos[:] = scene.data.qpos
    ds.qpos[scene.arm_qpos], dk.qpos[robot.arm_qpos_ids(kin)] = q, q
    ds.qpos[scene.finger_qpos], dk.qpos[robot.finger_qpos_ids(kin)] = 0.02, 0.02
    mujoco.mj_kinematics(m, ds)
    mujoco.mj_kinematics(kin, dk)
    for a, b in mapping.items():
        if not np.allclose(ds.xpos[a], dk.xpos[b], atol=1e-6):
            raise InvalidConfig(
                f"the scene's robot body {m.body(a).name!r} is not where robot.load_model() puts it"
            )
    return kin, mapping


def make_sphere_kernel(
    scene,
    padding: float = 0.002,
    *,
    self_padding: float = 0.0,
    capsule_tolerance: float = 0.001,
    max_normal_angle: float = math.radians(20.0),
    object_pose: np.ndarray | None = None,
    sizes: KernelSizes | None = None,
    kinematics: str = "chain",
) -> SphereModel:
    """Build the planning kernel's arrays for a scene (host side, once).

    Args:
        scene: a :class:`mjx_reorient.world.scene.Scene`; its ``data`` gives the obstacles' poses.
        padding: safety margin [m] between the robot (or the carried object) and obstacles, >= 0.
            2 mm keeps false alarms under 1% of free configurations (0.66% on 80k sampled
            configurations, BENCHMARKS.md; 5 mm gave 1.43%) and missed no contact.
        self_padding: safety margin [m] between robot links, >= 0. Zero by default: at joint4's
            upper limit the model's link3 and link5 capsules come within 1-2 mm of each other,
            so a self margin rejects a band of the joint range that MuJoCo C calls free.
        capsule_tolerance: largest excess [m] of a capsule's spheres over the capsule, > 0.
        max_normal_angle: angle step [rad] of the interpolated polytope planes, in (0, pi/2].
        object_pose: (7,) pose of the object at rest; default: where ``scene.data`` has it.
        sizes: padded array sizes (e.g. :data:`DEFAULT_SIZES`); default: the scene's own.
        kinematics: ``"chain"`` (:func:`chain_kinematics`) or ``"mjx"`` (``mjx.kinematics``).

    Kinematics run on an MJX model of the robot alone (``robot.load_model()``), the same for
    every scene, so with equal ``sizes`` kernels of different scenes share compiled code.

    Raises:
        InvalidConfig: bad arguments, a robot / obstacle geom type the kernel cannot model
            (robot: capsule, sphere, box; obstacles: box, mesh), a scene larger than ``sizes``,
            or a robot placed differently from ``robot.load_model()``.
    """
    if not (np.isfinite(padding) and padding >= 0):
        raise InvalidConfig(f"padding must be a finite number >= 0 [m], got {padding}")
    if not (np.isfinite(self_padding) and self_padding >= 0):
        raise InvalidConfig(f"self_padding must be a finite number >= 0 [m], got {self_padding}")
    if not (np.isfinite(capsule_tolerance) and capsule_tolerance > 0):
        raise InvalidConfig(f"capsule_tolerance must be > 0 [m], got {capsule_tolerance}")
    if kinematics not in ("chain", "mjx"):
        raise InvalidConfig(f"kinematics must be 'chain' or 'mjx', got {kinematics!r}")
    if not (0 < max_normal_angle <= math.pi / 2):
        raise InvalidConfig(f"max_normal_angle must be in (0, pi/2] rad, got {max_normal_angle}")
    sizes = KernelSizes() if sizes is None else sizes
    m, d = scene.model, mujoco.MjData(scene.model)
    d.qpos[:] = scene.data.qpos
    mujoco.mj_kinematics(m, d)
    kin, kin_body = _robot_kinematics_model(scene)
    G = mujoco.mjtGeom
    robot_geoms = [int(g) for g in scene.robot_geoms]
    object_geoms = [int(g) for g in scene.object_geoms]
    hand_bodies = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in HAND_BODIES}
    pairs = {(int(a), int(b)) for a, b in checked_geom_pairs(m)}

    def checked(a: int, b: int) -> bool:
        return (min(a, b), max(a, b)) in pairs

    # Robot: spheres and boxes in body frames.
    sph_geom, sph_body, sph_local, sph_radius = [], [], [], []
    box_geom, box_body, box_pos, box_rot, box_half = [], [], [], [], []
    cap_geom, cap_body, cap_local, cap_radius = [], [], [], []
    for g in robot_geoms:
        pos, rot = _geom_local(m, g)
        body = kin_body[int(m.geom_bodyid[g])]
        t = int(m.geom_type[g])
        if t in (int(G.mjGEOM_CAPSULE), int(G.mjGEOM_SPHERE)):
            half = float(m.geom_size[g, 1]) if t == int(G.mjGEOM_CAPSULE) else 0.0
            z, r = capsule_spheres(float(m.geom_size[g, 0]), half, capsule_tolerance)
            cap_geom.append(g)
            cap_body.append(body)
            cap_local.append([pos - rot[:, 2] * half, pos + rot[:, 2] * half])
            cap_radius.append(float(m.geom_size[g, 0]))
            for zi in z:
                sph_geom.append(g)
                sph_body.append(body)
                sph_local.append(pos + rot[:, 2] * zi)
                sph_radius.append(r)
        elif t == int(G.mjGEOM_BOX):
            box_geom.append(g)
            box_body.append(body)
            box_pos.append(pos)
            box_rot.append(rot)
            box_half.append(m.geom_size[g].copy())
        else:
            raise InvalidConfig(
                f"robot geom {m.geom(g).name!r} has type {G(t).name}; the kernel models "
                "capsule, sphere and box robot geoms"
            )
    if not sph_geom or not box_geom:
        raise InvalidConfig(
            "the robot needs at least one capsule/sphere and one box collision geom"
        )

    # Static obstacles: every other colliding geom that some robot geom is checked against.
    robot_set, object_set = set(robot_geoms), set(object_geoms)
    obstacles = sorted(
        {b for a, b in pairs if a in robot_set and b not in robot_set | object_set}
        | {a for a, b in pairs if b in robot_set and a not in robot_set | object_set}
        | {b for a, b in pairs if a in object_set and b not in robot_set}
        | {a for a, b in pairs if b in object_set and a not in robot_set}
    )
    ob_geom, ob_pos, ob_rot, ob_half = [], [], [], []
    oh_geom, oh_planes, oh_verts = [], [], []
    for g in obstacles:
        pos, rot = _geom_frame(m, d, g)
        t = int(m.geom_type[g])
        if t == int(G.mjGEOM_BOX):
            ob_geom.append(g)
            ob_pos.append(pos)
            ob_rot.append(rot)
            ob_half.append(m.geom_size[g].copy())
        elif t == int(G.mjGEOM_MESH):
            v = _mesh_vertices(m, g) @ rot.T + pos
            oh_geom.append(g)
            oh_planes.append(polytope_planes(v, max_normal_angle))
            oh_verts.append(v)
        else:
            raise InvalidConfig(
                f"obstacle geom {m.geom(g).name!r} has type {G(t).name}; the kernel models box "
                "and mesh obstacles"
            )
    n_boxes = max(len(ob_geom), 1) if sizes.n_boxes is None else sizes.n_boxes
    if len(ob_geom) > n_boxes:
        raise InvalidConfig(f"obstacles: {len(ob_geom)} boxes exceed the padded size {n_boxes}")
    while len(ob_geom) < n_boxes:  # stand-ins far away, masked off
        ob_geom, ob_pos = ob_geom + [-1], ob_pos + [np.full(3, 10 * FAR)]
        ob_rot, ob_half = ob_rot + [np.eye(3)], ob_half + [np.full(3, 1e-3)]
    obs_planes, obs_verts, oh_valid = _pad_polytopes(
        oh_planes, oh_verts, sizes.n_polytopes, sizes.n_planes, sizes.n_vertices, "obstacles"
    )
    oh_geom = oh_geom + [-1] * (len(oh_valid) - len(oh_geom))

    # The object's pieces in its own (body) frame.
    obj_planes, obj_verts = [], []
    for g in object_geoms:
        if m.geom_type[g] != int(G.mjGEOM_MESH):
            raise InvalidConfig(f"object geom {m.geom(g).name!r} is not a mesh")
        pos, rot = _geom_local(m, g)
        v = _mesh_vertices(m, g) @ rot.T + pos
        obj_planes.append(polytope_planes(v, max_normal_angle))
        obj_verts.append(v)
    obj_P, obj_V, obj_valid = _pad_polytopes(
        obj_planes,
        obj_verts,
        sizes.n_object_pieces,
        sizes.n_object_planes,
        sizes.n_object_vertices,
        "object",
    )
    if object_pose is None:
        body = scene.object_body
        object_T = np.eye(4)
        object_T[:3, :3] = d.xmat[body].reshape(3, 3)
        object_T[:3, 3] = d.xpos[body]
    else:
        object_T = pose_to_matrix(check_pose(object_pose, "object_pose"))

    def mask(rows: Sequence[int], cols: Sequence[int]) -> np.ndarray:
        return np.array([[c >= 0 and checked(r, c) for c in cols] for r in rows], dtype=bool)

    def any_obj(rows: Sequence[int]) -> np.ndarray:
        return np.array([any(checked(r, o) for o in object_geoms) for r in rows], dtype=bool)

    m_sph_obj, m_box_obj = any_obj(sph_geom), any_obj(box_geom)
    not_hand_s = np.array([m.geom_bodyid[g] not in hand_bodies for g in sph_geom])
    not_hand_b = np.array([m.geom_bodyid[g] not in hand_bodies for g in box_geom])
    m_held_box = any_obj(ob_geom) & (np.asarray(ob_geom) >= 0)
    m_held_poly = any_obj(oh_geom) & (np.asarray(oh_geom) >= 0)

    # Self-collision: element pairs of the robot geom pairs MuJoCo checks.
    sph_of = {g: [i for i, sg in enumerate(sph_geom) if sg == g] for g in robot_geoms}
    cap_of = {g: [i for i, cg in enumerate(cap_geom) if cg == g] for g in robot_geoms}
    box_of = {g: [i for i, bg in enumerate(box_geom) if bg == g] for g in robot_geoms}
    cc, sb, bb = [], [], []
    for a, b in sorted(pairs):
        if a not in robot_set or b not in robot_set:
            continue
        cc += [(i, j) for i in cap_of[a] for j in cap_of[b]]
        sb += [(i, j) for i in sph_of[a] for j in box_of[b]]
        sb += [(i, j) for i in sph_of[b] for j in box_of[a]]
        bb += [(i, j) for i in box_of[a] for j in box_of[b]]
    self_valid = np.array([bool(cc), bool(sb), bool(bb)])
    cc, sb, bb = cc or [(0, 0)], sb or [(0, 0)], bb or [(0, 0)]

    obs_bb = bounding_boxes(obs_verts)
    obj_bb = bounding_boxes(obj_V)
    mx = mjx.put_model(kin)
    tcp = mujoco.mj_name2id(kin, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)
    f32 = jnp.float32
    return SphereModel(
        mjx_model=mx,
        chain=make_chain_model(kin),
        kinematics=kinematics,
        data0=mjx.make_data(mx),
        qpos0=jnp.asarray(kin.qpos0, f32),
        arm_qpos=jnp.asarray(robot.arm_qpos_ids(kin), jnp.int32),
        finger_qpos=jnp.asarray(robot.finger_qpos_ids(kin), jnp.int32),
        tcp_site=jnp.asarray(tcp, jnp.int32),
        padding=jnp.asarray(padding, f32),
        self_padding=jnp.asarray(self_padding, f32),
        sph_body=jnp.asarray(sph_body, jnp.int32),
        sph_local=jnp.asarray(np.array(sph_local), f32),
        sph_radius=jnp.asarray(sph_radius, f32),
        box_body=jnp.asarray(box_body, jnp.int32),
        box_local_pos=jnp.asarray(np.array(box_pos), f32),
        box_local_rot=jnp.asarray(np.array(box_rot), f32),
        box_half=jnp.asarray(np.array(box_half), f32),
        obs_box_pos=jnp.asarray(np.array(ob_pos), f32),
        obs_box_rot=jnp.asarray(np.array(ob_rot), f32),
        obs_box_half=jnp.asarray(np.array(ob_half), f32),
        obs_box_is_table=jnp.asarray(np.asarray(ob_geom) == scene.table_geom),
        obs_planes=jnp.asarray(obs_planes, f32),
        obs_verts=jnp.asarray(obs_verts, f32),
        obj_planes=jnp.asarray(obj_P, f32),
        obj_verts=jnp.asarray(obj_V, f32),
        obj_valid=jnp.asarray(obj_valid),
        obs_obb_pos=jnp.asarray(obs_bb[0], f32),
        obs_obb_rot=jnp.asarray(obs_bb[1], f32),
        obs_obb_half=jnp.asarray(obs_bb[2], f32),
        obj_obb_pos=jnp.asarray(obj_bb[0], f32),
        obj_obb_rot=jnp.asarray(obj_bb[1], f32),
        obj_obb_half=jnp.asarray(obj_bb[2], f32),
        object_T=jnp.asarray(object_T, f32),
        m_sph_box=jnp.asarray(mask(sph_geom, ob_geom)),
        m_sph_poly=jnp.asarray(mask(sph_geom, oh_geom)),
        m_box_box=jnp.asarray(mask(box_geom, ob_geom)),
        m_box_poly=jnp.asarray(mask(box_geom, oh_geom)),
        m_sph_obj=jnp.asarray(m_sph_obj),
        m_box_obj=jnp.asarray(m_box_obj),
        m_sph_held=jnp.asarray(m_sph_obj & not_hand_s),
        m_box_held=jnp.asarray(m_box_obj & not_hand_b),
        m_held_box=jnp.asarray(m_held_box),
        m_held_poly=jnp.asarray(m_held_poly),
        cap_body=jnp.asarray(cap_body, jnp.int32),
        cap_local=jnp.asarray(np.array(cap_local), f32),
        cap_radius=jnp.asarray(cap_radius, f32),
        self_cc=jnp.asarray(cc, jnp.int32),
        self_sb=jnp.asarray(sb, jnp.int32),
        self_bb=jnp.asarray(bb, jnp.int32),
        self_valid=jnp.asarray(self_valid),
    )


def set_object_pose(params: SphereModel, pose) -> SphereModel:
    """The same kernel with the object at rest at ``pose`` (7,) (pure; jittable)."""
    pose = jnp.asarray(pose, jnp.float32)
    w, x, y, z = pose[3], pose[4], pose[5], pose[6]
    n = jnp.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    rot = jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    T = jnp.eye(4, dtype=jnp.float32).at[:3, :3].set(rot).at[:3, 3].set(pose[:3])
    return params.replace(object_T=T)


# ---------------------------------------------------------------------------------------------
# Distance primitives (one query; shapes broadcast). All return lower bounds of the distance [m].


def _dot(a: jax.Array, b: jax.Array) -> jax.Array:
    """Dot product over the last axis of size 3, written out so XLA fuses it into reductions."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _sdf_box(p: jax.Array, pos: jax.Array, rot: jax.Array, half: jax.Array) -> jax.Array:
    """Exact signed distance of points ``p`` (..., 3) to boxes (..., 3), (..., 3, 3), (..., 3)."""
    rel = p - pos
    local = jnp.stack([_dot(rel, rot[..., :, i]) for i in range(3)], axis=-1)
    q = jnp.abs(local) - half
    outside = jnp.sqrt(jnp.sum(jnp.maximum(q, 0.0) ** 2, axis=-1) + 1e-20)
    outside = jnp.where(jnp.all(q <= 0.0, axis=-1), 0.0, outside)
    inside = jnp.minimum(jnp.max(q, axis=-1), 0.0)
    return outside + inside


PLANE_CHUNK = 16
"""Planes evaluated per step of :func:`_sdf_planes_at`'s scan."""


def _sdf_planes_at(p: jax.Array, planes: jax.Array, idx: jax.Array) -> jax.Array:
    """Lower bound of the signed distance of points ``p`` (N, 3) to polytopes ``planes[idx]``
    (planes (O, P, 4) ``[n, h]``, idx (N,) int): ``max(n . p - h)`` over each one's planes.

    A scan over chunks of :data:`PLANE_CHUNK` planes keeps the running max and gathers one
    chunk per step: no (N, P, 4) copy, and it compiles in seconds, where one fused reduction
    over all planes of a larger version of this term compiled for minutes on an H100 (XLA's
    reduction emitter).
    """
    n_planes = planes.shape[-2]
    n = -(-n_planes // PLANE_CHUNK)
    extra = n * PLANE_CHUNK - n_planes
    if extra:
        filler = jnp.broadcast_to(
            jnp.array([0.0, 0.0, 0.0, FAR], planes.dtype), planes.shape[:-2] + (extra, 4)
        )
        planes = jnp.concatenate([planes, filler], axis=-2)
    chunks = jnp.moveaxis(planes.reshape(planes.shape[0], n, PLANE_CHUNK, 4), 1, 0)
    pb = p[:, None, :]

    def step(acc, pl):
        pl = pl[idx]  # (N, PLANE_CHUNK, 4)
        return jnp.maximum(acc, jnp.max(_dot(pb, pl[..., :3]) - pl[..., 3], axis=-1)), None

    acc, _ = jax.lax.scan(step, jnp.full(p.shape[:-1], -FAR, p.dtype), chunks)
    return acc


NEAR_SPHERE_PAIRS = 16
"""Sphere-polytope pairs per configuration (and per term) refined with the polytope's planes."""
NEAR_BOX_PAIRS = 4
"""Box-polytope pairs per configuration (and per term) refined with the polytope's planes."""


def _refine(lb: jax.Array, k: int, exact: Callable[[jax.Array], jax.Array]) -> jax.Array:
    """Smallest distance over pairs whose lower bounds ``lb`` (any shape) are cheap but loose.

    The ``k`` pairs with the smallest bounds get the tighter bound ``exact(flat_indices)`` (k,);
    every other pair keeps its cheap one, so the result (the min over all) is still a lower
    bound of the true smallest distance: a configuration with more than ``k`` close pairs may be
    called colliding too eagerly, never free wrongly. Masked pairs carry ``FAR``.
    """
    flat = lb.reshape(-1)
    n = flat.shape[0]
    head = min(k, n)
    neg, idx = jax.lax.top_k(-flat, min(k + 1, n))
    best = jnp.maximum(exact(idx[:head]), -neg[:head])
    rest = -neg[head] if n > k else jnp.asarray(FAR, flat.dtype)
    return jnp.minimum(jnp.min(best), rest)


def _box_radius(axes: jax.Array, rot: jax.Array, half: jax.Array) -> jax.Array:
    """Half width of boxes (rot (..., 3, 3), half (..., 3)) along unit ``axes`` (..., A, 3)."""
    return sum(half[..., None, i] * jnp.abs(_dot(axes, rot[..., None, :, i])) for i in range(3))


def _sat_box_box(pa, ra, ha, pb, rb, hb) -> jax.Array:
    """Largest separation of two boxes over the 15 axes of the separating-axis test.

    Exact for overlap (negative: the smallest penetration depth), a lower bound of the distance.
    """
    ra, rb = jnp.broadcast_arrays(ra, rb)
    axes = [ra[..., :, i] for i in range(3)] + [rb[..., :, j] for j in range(3)]
    axes += [jnp.cross(ra[..., :, i], rb[..., :, j]) for i in range(3) for j in range(3)]
    ax = jnp.stack(axes, axis=-2)  # (..., 15, 3)
    norm = jnp.sqrt(_dot(ax, ax))
    ok = norm > 1e-6
    ax = ax / jnp.where(ok, norm, 1.0)[..., None]
    gap = (
        jnp.abs(_dot(ax, (pb - pa)[..., None, :]))
        - _box_radius(ax, ra, ha)
        - _box_radius(ax, rb, hb)
    )
    return jnp.max(jnp.where(ok, gap, -FAR), axis=-1)


def _sat_box_poly(pos, rot, half, planes, verts) -> jax.Array:
    """Separation lower bound of boxes vs polytopes (planes (..., P, 4), verts (..., V, 3)).

    Axes: the polytope's plane normals and the box's three axes (no edge-edge axes).
    """
    n = planes[..., :3]
    gap_p = _dot(n, pos[..., None, :]) - _box_radius(n, rot, half) - planes[..., 3]
    gap_p = jnp.max(gap_p, axis=-1)
    gaps = [gap_p]
    for i in range(3):
        a = rot[..., :, i]
        proj = _dot(verts, a[..., None, :])  # (..., V)
        c = _dot(pos, a)
        gaps.append(
            jnp.maximum(
                jnp.min(proj, -1) - (c + half[..., i]), (c - half[..., i]) - jnp.max(proj, -1)
            )
        )
    return jnp.max(jnp.stack(gaps, axis=-1), axis=-1)


def _sat_poly_poly(pa, va, pb, vb) -> jax.Array:
    """Separation lower bound of two polytopes over both sets of plane normals."""
    gap_a = jnp.min(_dot(vb[..., None, :, :], pa[..., :, None, :3]), -1)
    gap_a = jnp.max(gap_a - pa[..., 3], axis=-1)
    gap_b = jnp.min(_dot(va[..., None, :, :], pb[..., :, None, :3]), -1)
    gap_b = jnp.max(gap_b - pb[..., 3], axis=-1)
    return jnp.maximum(gap_a, gap_b)


def _segment_distance(p1, q1, p2, q2) -> jax.Array:
    """Exact distance between segments ``p1 q1`` and ``p2 q2`` (..., 3) [m].

    Minimizes over the clamped segment parameters in closed form (the classic two-step clamp:
    the lines' closest parameters, clamped, then the other parameter re-solved and clamped).
    """
    d1, d2, w = q1 - p1, q2 - p2, p1 - p2
    a, e = _dot(d1, d1), _dot(d2, d2)
    b, c, f = _dot(d1, d2), _dot(d1, w), _dot(d2, w)
    a_s, e_s = jnp.maximum(a, 1e-12), jnp.maximum(e, 1e-12)
    denom = a * e - b * b
    s = jnp.where(
        denom > 1e-12 * a_s * e_s,
        jnp.clip((b * f - c * e) / jnp.maximum(denom, 1e-30), 0.0, 1.0),
        0.0,
    )
    t = (b * s + f) / e_s
    t_c = jnp.clip(t, 0.0, 1.0)
    s = jnp.where(t != t_c, jnp.clip((b * t_c - c) / a_s, 0.0, 1.0), s)
    diff = (p1 + d1 * s[..., None]) - (p2 + d2 * t_c[..., None])
    return jnp.sqrt(_dot(diff, diff) + 1e-20)


def _move_planes(planes: jax.Array, T: jax.Array) -> jax.Array:
    """Planes (..., P, 4) given in a frame moved by the rigid transform T (4, 4) to the world."""
    n = jnp.einsum("ij,...pj->...pi", T[:3, :3], planes[..., :3])
    return jnp.concatenate([n, (planes[..., 3] + _dot(n, T[:3, 3]))[..., None]], axis=-1)


def _move_points(p: jax.Array, T: jax.Array) -> jax.Array:
    return jnp.einsum("ij,...j->...i", T[:3, :3], p) + T[:3, 3]


def _masked_min(values: jax.Array, mask: jax.Array) -> jax.Array:
    return jnp.min(jnp.where(mask, values, FAR))


# ---------------------------------------------------------------------------------------------
# The kernel


def check_config(
    params: SphereModel,
    q: jax.Array,
    finger: jax.Array | float = robot.FINGER_MAX,
    attach_T: jax.Array | None = None,
    allow_table: jax.Array | bool = False,
) -> tuple[jax.Array, jax.Array]:
    """Collision test of one arm configuration (pure; jit and vmap it from outside).

    Args:
        params: the kernel's arrays (:func:`make_sphere_kernel`).
        q: (7,) arm joint angles [rad].
        finger: opening of each finger [m] (both finger joints), in [0, 0.04].
        attach_T: None (hand empty, the object rests at ``params.object_T``), or (4, 4) pose of the
            carried object in the tcp frame: the object then moves with the tcp and is tested
            against the table, clutter and the arm links (not the hand or fingers).
        allow_table: with a carried object, skip object-table tests (lifting, setting down).

    Returns:
        ``(collides, signed_distance)``: bool and float32 scalars; ``signed_distance`` [m] is a
        lower bound of the smallest distance over the checked pairs minus the pair's padding
        (``padding`` or ``self_padding``; negative: penetration or within the padding), capped
        at :data:`FAR`;
        ``collides = signed_distance < 0``.
    """
    p = params
    qpos = p.qpos0.at[p.arm_qpos].set(jnp.asarray(q, jnp.float32))
    qpos = qpos.at[p.finger_qpos].set(jnp.asarray(finger, jnp.float32))
    if p.kinematics == "mjx":
        d = mjx.kinematics(p.mjx_model, p.data0.replace(qpos=qpos))
        xpos, xmat, site_xpos, site_xmat = d.xpos, d.xmat, d.site_xpos, d.site_xmat
    else:
        xpos, xmat, site_xpos, site_xmat = chain_kinematics(p.chain, qpos)

    # World spheres (S, 3) and robot boxes (K, 3), (K, 3, 3).
    c = xpos[p.sph_body] + jnp.einsum("sij,sj->si", xmat[p.sph_body], p.sph_local)
    r = p.sph_radius
    bpos = xpos[p.box_body] + jnp.einsum("kij,kj->ki", xmat[p.box_body], p.box_local_pos)
    brot = jnp.einsum("kij,kjl->kil", xmat[p.box_body], p.box_local_rot)
    bhalf = p.box_half

    dists = []
    # Robot vs static obstacles. Boxes exactly; polytopes through their bounding boxes, refined
    # with the polytopes' planes for the nearest pairs (see _refine).
    d_sb = _sdf_box(c[:, None], p.obs_box_pos[None], p.obs_box_rot[None], p.obs_box_half[None])
    dists.append(_masked_min(d_sb - r[:, None], p.m_sph_box))
    n_poly = p.obs_planes.shape[0]
    lb = _sdf_box(c[:, None], p.obs_obb_pos[None], p.obs_obb_rot[None], p.obs_obb_half[None])
    lb = jnp.where(p.m_sph_poly, lb - r[:, None], FAR)
    dists.append(
        _refine(
            lb,
            NEAR_SPHERE_PAIRS,
            lambda i: _sdf_planes_at(c[i // n_poly], p.obs_planes, i % n_poly) - r[i // n_poly],
        )
    )
    d_bb = _sat_box_box(
        bpos[:, None], brot[:, None], bhalf[:, None],
        p.obs_box_pos[None], p.obs_box_rot[None], p.obs_box_half[None],
    )  # fmt: skip
    dists.append(_masked_min(d_bb, p.m_box_box))
    lb = _sat_box_box(
        bpos[:, None], brot[:, None], bhalf[:, None],
        p.obs_obb_pos[None], p.obs_obb_rot[None], p.obs_obb_half[None],
    )  # fmt: skip
    lb = jnp.where(p.m_box_poly, lb, FAR)

    def box_poly(i):
        k, o = i // n_poly, i % n_poly
        return _sat_box_poly(bpos[k], brot[k], bhalf[k], p.obs_planes[o], p.obs_verts[o])

    dists.append(_refine(lb, NEAR_BOX_PAIRS, box_poly))

    # Self-collision.
    ends = xpos[p.cap_body, None] + jnp.einsum("cij,cej->cei", xmat[p.cap_body], p.cap_local)
    i, j = p.self_cc[:, 0], p.self_cc[:, 1]
    seg = _segment_distance(ends[i, 0], ends[i, 1], ends[j, 0], ends[j, 1])
    d_ss = seg - p.cap_radius[i] - p.cap_radius[j]
    self_d = [jnp.where(p.self_valid[0], jnp.min(d_ss), FAR)]
    i, k = p.self_sb[:, 0], p.self_sb[:, 1]
    d_sbx = _sdf_box(c[i], bpos[k], brot[k], bhalf[k]) - r[i]
    self_d.append(jnp.where(p.self_valid[1], jnp.min(d_sbx), FAR))
    k1, k2 = p.self_bb[:, 0], p.self_bb[:, 1]
    d_bbx = _sat_box_box(bpos[k1], brot[k1], bhalf[k1], bpos[k2], brot[k2], bhalf[k2])
    self_d.append(jnp.where(p.self_valid[2], jnp.min(d_bbx), FAR))

    # The object: at rest (an obstacle) or carried by the tcp. Robot spheres and boxes are
    # tested in the object's frame, where its pieces' planes are stored.
    if attach_T is None:
        T = p.object_T
        m_sph, m_box = p.m_sph_obj, p.m_box_obj
    else:
        tcp = jnp.eye(4, dtype=jnp.float32)
        tcp = tcp.at[:3, :3].set(site_xmat[p.tcp_site].reshape(3, 3))
        tcp = tcp.at[:3, 3].set(site_xpos[p.tcp_site])
        T = tcp @ jnp.asarray(attach_T, jnp.float32)
        m_sph, m_box = p.m_sph_held, p.m_box_held
    R, t = T[:3, :3], T[:3, 3]
    n_obj = p.obj_planes.shape[0]
    c_o = (c - t) @ R  # sphere centres in the object frame
    lb = _sdf_box(c_o[:, None], p.obj_obb_pos[None], p.obj_obb_rot[None], p.obj_obb_half[None])
    lb = jnp.where(m_sph[:, None] & p.obj_valid[None], lb - r[:, None], FAR)
    dists.append(
        _refine(
            lb,
            NEAR_SPHERE_PAIRS,
            lambda i: _sdf_planes_at(c_o[i // n_obj], p.obj_planes, i % n_obj) - r[i // n_obj],
        )
    )
    bpos_o = (bpos - t) @ R
    brot_o = jnp.einsum("ji,kjl->kil", R, brot)
    lb = _sat_box_box(
        bpos_o[:, None], brot_o[:, None], bhalf[:, None],
        p.obj_obb_pos[None], p.obj_obb_rot[None], p.obj_obb_half[None],
    )  # fmt: skip
    lb = jnp.where(m_box[:, None] & p.obj_valid[None], lb, FAR)

    def box_obj(i):
        k, h = i // n_obj, i % n_obj
        return _sat_box_poly(bpos_o[k], brot_o[k], bhalf[k], p.obj_planes[h], p.obj_verts[h])

    dists.append(_refine(lb, NEAR_BOX_PAIRS, box_obj))
    if attach_T is not None:
        # The carried object's pieces (their bounding boxes, in the world) vs obstacles.
        hpos = p.obj_obb_pos @ R.T + t
        hrot = jnp.einsum("ij,hjl->hil", R, p.obj_obb_rot)
        hhalf = p.obj_obb_half
        n_box = p.obs_box_pos.shape[0]
        lb = _sat_box_box(
            hpos[:, None], hrot[:, None], hhalf[:, None],
            p.obs_box_pos[None], p.obs_box_rot[None], p.obs_box_half[None],
        )  # fmt: skip
        m_ob = p.m_held_box & ~(jnp.asarray(allow_table) & p.obs_box_is_table)
        lb = jnp.where(m_ob[None] & p.obj_valid[:, None], lb, FAR)

        def held_box(i):
            h, b = i // n_box, i % n_box
            # The obstacle box in the object frame against the piece's own planes.
            pos = (p.obs_box_pos[b] - t) @ R
            rot = R.T @ p.obs_box_rot[b]
            return _sat_box_poly(pos, rot, p.obs_box_half[b], p.obj_planes[h], p.obj_verts[h])

        dists.append(_refine(lb, NEAR_BOX_PAIRS, held_box))
        lb = _sat_box_box(
            hpos[:, None], hrot[:, None], hhalf[:, None],
            p.obs_obb_pos[None], p.obs_obb_rot[None], p.obs_obb_half[None],
        )  # fmt: skip
        lb = jnp.where(p.m_held_poly[None] & p.obj_valid[:, None], lb, FAR)

        def held_poly(i):
            h, o = i // n_poly, i % n_poly
            op = _move_planes(p.obj_planes[h], T)
            ov = _move_points(p.obj_verts[h], T)
            return _sat_poly_poly(op, ov, p.obs_planes[o], p.obs_verts[o])

        dists.append(_refine(lb, NEAR_BOX_PAIRS, held_poly))

    sd = jnp.minimum(
        jnp.min(jnp.stack(dists)) - p.padding, jnp.min(jnp.stack(self_d)) - p.self_padding
    )
    sd = jnp.minimum(sd, FAR)
    return sd < 0.0, sd


class BatchChecker:
    """Impure shell: checks (B, 7) configurations in fixed-size batches (compiled once per mode).

    Args:
        params: the kernel's arrays.
        batch_size: configurations per compiled call; shorter inputs are padded, longer ones
            split, so the function is traced once per (attached or not) mode.

    Attributes:
        trace_count: how many times the batched function has been traced (tests watch it).
    """

    def __init__(self, params: SphereModel, batch_size: int = 4096):
        if int(batch_size) < 1:
            raise InvalidConfig(f"batch_size must be >= 1, got {batch_size}")
        self.params = params
        self.batch_size = int(batch_size)
        self.trace_count = 0

        def free_fn(params, Q, finger, allow_table):
            self.trace_count += 1
            f = lambda q: check_config(params, q, finger, None, allow_table)  # noqa: E731
            return jax.vmap(f)(Q)

        def held_fn(params, Q, finger, attach_T, allow_table):
            self.trace_count += 1
            f = lambda q: check_config(params, q, finger, attach_T, allow_table)  # noqa: E731
            return jax.vmap(f)(Q)

        self._free = jax.jit(free_fn)
        self._held = jax.jit(held_fn)

    def distances(
        self,
        Q: np.ndarray,
        finger: float = robot.FINGER_MAX,
        attach_T: np.ndarray | None = None,
        allow_table: bool = False,
    ) -> np.ndarray:
        """Signed-distance lower bounds minus padding, shape (B,), [m] (see :func:`check_config`).

        Raises:
            InvalidConfig: if ``Q`` is not (B, 7) finite values or ``attach_T`` not (4, 4).
        """
        Q = np.asarray(Q, dtype=np.float32)
        if Q.ndim != 2 or Q.shape[1] != 7:
            raise InvalidConfig(f"Q: expected shape (B, 7), got {Q.shape}")
        if not np.all(np.isfinite(Q)):
            raise InvalidConfig("Q: contains NaN or infinite values")
        if attach_T is not None:
            attach_T = np.asarray(attach_T, dtype=np.float32)
            if attach_T.shape != (4, 4) or not np.all(np.isfinite(attach_T)):
                raise InvalidConfig(
                    f"attach_T: expected a finite (4, 4) transform, got shape {attach_T.shape}"
                )
        n, bs = len(Q), self.batch_size
        out = np.empty(n, dtype=np.float32)
        finger = np.float32(finger)
        allow = np.bool_(allow_table)
        for start in range(0, n, bs):
            chunk = Q[start : start + bs]
            m = len(chunk)
            if m < bs:
                chunk = np.concatenate([chunk, np.repeat(chunk[-1:], bs - m, axis=0)])
            if attach_T is None:
                _, sd = self._free(self.params, chunk, finger, allow)
            else:
                _, sd = self._held(self.params, chunk, finger, attach_T, allow)
            out[start : start + m] = np.asarray(sd)[:m]
        return out

    def check(
        self,
        Q: np.ndarray,
        finger: float = robot.FINGER_MAX,
        attach_T: np.ndarray | None = None,
        allow_table: bool = False,
    ) -> np.ndarray:
        """Whether each configuration collides, shape (B,) bool (see :meth:`distances`)."""
        return self.distances(Q, finger, attach_T, allow_table) < 0.0


# ---------------------------------------------------------------------------------------------
# Second backend: MJX's own contact pipeline (measured, not used for planning)


@struct.dataclass
class ContactModel:
    """Arrays of the MJX-contact backend (:func:`make_contact_model`)."""

    mjx_model: mjx.Model
    """The scene on MJX with obstacle-obstacle pairs switched off."""
    data0: mjx.Data
    """Template data."""
    qpos0: jax.Array
    """(nq,) qpos of the scene."""
    arm_qpos: jax.Array
    """(7,) int qpos addresses of the arm joints."""
    finger_qpos: jax.Array
    """(2,) int qpos addresses of the finger joints."""


def robot_contact_model(scene) -> mujoco.MjModel:
    """A copy of the scene's model in which only pairs involving a robot geom collide.

    Obstacles (table, clutter, the object at rest) keep their conaffinity but lose their contype,
    so obstacle-obstacle pairs (the object resting on the table) are never tested; ``ncon > 0``
    then means "the robot touches something". Used by the MJX-contact backend and the MuJoCo C
    throughput benchmarks.
    """
    m = copy.copy(scene.model)
    robot_set = set(int(g) for g in scene.robot_geoms)
    robot_bits = int(np.bitwise_or.reduce(m.geom_contype[list(robot_set)]))
    for g in range(m.ngeom):
        if g in robot_set or (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0):
            continue
        m.geom_contype[g] = 0
        m.geom_conaffinity[g] = robot_bits
    return m


def make_contact_model(scene) -> ContactModel:
    """The MJX-contact backend's arrays: the scene with only robot-involving pairs colliding."""
    m = robot_contact_model(scene)
    mx = mjx.put_model(m)
    return ContactModel(
        mjx_model=mx,
        data0=mjx.make_data(mx),
        qpos0=jnp.asarray(scene.data.qpos, jnp.float32),
        arm_qpos=jnp.asarray(scene.arm_qpos, jnp.int32),
        finger_qpos=jnp.asarray(scene.finger_qpos, jnp.int32),
    )


def mjx_contact_check(
    cm: ContactModel, q: jax.Array, finger: jax.Array | float = robot.FINGER_MAX
) -> tuple[jax.Array, jax.Array]:
    """MJX's ``kinematics`` + ``collision`` for one configuration (pure; jit and vmap it).

    Args:
        cm: the backend's arrays (:func:`make_contact_model`).
        q: (7,) arm joint angles [rad].
        finger: opening of each finger [m].

    Returns:
        ``(collides, min_dist)``: whether some contact has negative distance, and the smallest
        contact distance [m] (capped at :data:`FAR`; MJX reports distances of non-touching pairs
        only within their margin).
    """
    qpos = cm.qpos0.at[cm.arm_qpos].set(jnp.asarray(q, jnp.float32))
    qpos = qpos.at[cm.finger_qpos].set(jnp.asarray(finger, jnp.float32))
    d = mjx.kinematics(cm.mjx_model, cm.data0.replace(qpos=qpos))
    d = mjx.collision(cm.mjx_model, d)
    dist = d._impl.contact.dist
    md = jnp.minimum(jnp.min(dist, initial=FAR), FAR)
    return md < 0.0, md


# ---------------------------------------------------------------------------------------------
# MuJoCo C reference


class ReferenceChecker:
    """MuJoCo C ground truth of :func:`check_config`'s query (``mj_kinematics`` + ``mj_collision``).

    Uses the scene's own model; the object at rest is where ``scene.data`` has it (or
    ``object_pose``). Only contacts the kernel models count: those involving a robot geom, and,
    with a carried object, the object's contacts except with the hand and fingers (and the table
    when ``allow_table``).
    """

    def __init__(self, scene, object_pose: np.ndarray | None = None):
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        self.qpos0 = scene.data.qpos.copy()
        if object_pose is not None:
            a = scene.object_qpos
            self.qpos0[a : a + 7] = check_pose(object_pose, "object_pose")
        self.arm_qpos, self.finger_qpos = scene.arm_qpos, scene.finger_qpos
        self.object_qpos = scene.object_qpos
        m = self.model
        self.is_robot = np.zeros(m.ngeom, dtype=bool)
        self.is_robot[scene.robot_geoms] = True
        self.is_object = np.zeros(m.ngeom, dtype=bool)
        self.is_object[scene.object_geoms] = True
        hand = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in HAND_BODIES]
        self.is_hand = np.isin(m.geom_bodyid, hand) & self.is_robot
        self.is_table = np.arange(m.ngeom) == scene.table_geom
        self.tcp = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)

    def min_distance(
        self,
        q: np.ndarray,
        finger: float = robot.FINGER_MAX,
        attach_T: np.ndarray | None = None,
        allow_table: bool = False,
    ) -> float:
        """Smallest distance [m] of the relevant contacts (``inf`` if there is none)."""
        m, d = self.model, self.data
        d.qpos[:] = self.qpos0
        d.qpos[self.arm_qpos] = q
        d.qpos[self.finger_qpos] = finger
        if attach_T is not None:
            mujoco.mj_kinematics(m, d)
            tcp = np.eye(4)
            tcp[:3, :3] = d.site_xmat[self.tcp].reshape(3, 3)
            tcp[:3, 3] = d.site_xpos[self.tcp]
            T = tcp @ np.asarray(attach_T, dtype=float)
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, T[:3, :3].reshape(-1))
            a = self.object_qpos
            d.qpos[a : a + 3] = T[:3, 3]
            d.qpos[a + 3 : a + 7] = quat
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        if d.ncon == 0:
            return math.inf
        geom = d.contact.geom[: d.ncon]
        dist = d.contact.dist[: d.ncon]
        g1, g2 = geom[:, 0], geom[:, 1]
        rob1, rob2 = self.is_robot[g1], self.is_robot[g2]
        obj1, obj2 = self.is_object[g1], self.is_object[g2]
        if attach_T is None:
            relevant = rob1 | rob2
        else:
            hand = self.is_hand[g1] | self.is_hand[g2]
            table = self.is_table[g1] | self.is_table[g2]
            with_obj = obj1 | obj2
            relevant = ((rob1 | rob2) & ~with_obj) | (with_obj & ~hand & ~(table & allow_table))
        if not np.any(relevant):
            return math.inf
        return float(dist[relevant].min())

    def min_distances(
        self,
        Q: np.ndarray,
        finger: float = robot.FINGER_MAX,
        attach_T: np.ndarray | None = None,
        allow_table: bool = False,
    ) -> np.ndarray:
        """:meth:`min_distance` of each row of ``Q`` (B, 7), shape (B,), [m]."""
        return np.array([self.min_distance(q, finger, attach_T, allow_table) for q in Q])


# ---------------------------------------------------------------------------------------------
# Agreement with MuJoCo C: test distributions and rates


@dataclass(frozen=True)
class Agreement:
    """How a collision test agrees with MuJoCo C on a set of configurations.

    A configuration is *penetrating* when MuJoCo C's smallest relevant contact distance is below
    ``-tol``, *free* when MuJoCo C reports no relevant contact with negative distance; the ones in
    between (touching within ``tol``) count for neither rate.
    """

    n: int
    """Configurations compared."""
    n_penetrating: int
    """Penetrating by more than ``tol`` in MuJoCo C."""
    n_free: int
    """Free in MuJoCo C."""
    missed: int
    """Penetrating ones the tested backend called free (must be 0 for the planning kernel)."""
    false_alarms: int
    """Free ones the tested backend called colliding."""
    tol: float
    """Penetration tolerance [m]."""

    @property
    def miss_rate(self) -> float:
        """``missed / n_penetrating`` (0 when nothing penetrates)."""
        return self.missed / max(self.n_penetrating, 1)

    @property
    def false_alarm_rate(self) -> float:
        """``false_alarms / n_free`` (0 when nothing is free)."""
        return self.false_alarms / max(self.n_free, 1)

    def to_dict(self) -> dict:
        """Fields and both rates, for tables and JSON."""
        return {
            **asdict(self),
            "miss_rate": self.miss_rate,
            "false_alarm_rate": self.false_alarm_rate,
        }


def agreement(collides: np.ndarray, reference_dist: np.ndarray, tol: float = 1e-3) -> Agreement:
    """Compare a backend's verdicts (B,) bool with MuJoCo C's distances (B,) [m] (``inf``: none)."""
    collides = np.asarray(collides, dtype=bool)
    ref = np.asarray(reference_dist, dtype=float)
    if collides.shape != ref.shape:
        raise InvalidConfig(f"shapes differ: verdicts {collides.shape}, distances {ref.shape}")
    pen, free = ref < -tol, ref >= 0.0
    return Agreement(
        n=int(ref.size),
        n_penetrating=int(pen.sum()),
        n_free=int(free.sum()),
        missed=int((pen & ~collides).sum()),
        false_alarms=int((free & collides).sum()),
        tol=float(tol),
    )


CONFIG_KINDS = ("uniform", "lines", "low", "low_lines")
"""Kinds of :func:`sample_configs`."""


def _low_configs(
    rng: np.random.Generator, n: int, table_height: float, band: tuple[float, float]
) -> np.ndarray:
    """Uniform configurations whose tcp is ``band`` [m] above (or below) the table top."""
    out, have = [], 0
    while have < n:
        Q = rng.uniform(robot.JOINT_LOWER, robot.JOINT_UPPER, size=(4 * n + 64, 7))
        z = robot.dh_forward_kinematics(Q)[:, 2, 3] - table_height
        Q = Q[(z >= band[0]) & (z <= band[1])]
        out.append(Q)
        have += len(Q)
    return np.concatenate(out)[:n]


def sample_configs(
    rng: np.random.Generator,
    n: int,
    kind: str = "uniform",
    table_height: float = 0.0,
    band: tuple[float, float] = (-0.02, 0.15),
) -> np.ndarray:
    """Test configurations of the agreement benchmarks, shape (n, 7), [rad], within joint limits.

    Kinds: ``uniform`` (uniform in the joint box); ``lines`` (uniform points on segments between
    two uniform configurations); ``low`` (uniform ones whose tcp lies ``band`` [m] above the table
    top: the hand near the table); ``low_lines`` (points on segments between two ``low`` ones,
    sweeping the hand over the table, where planning queries are hard).

    Raises:
        InvalidConfig: for an unknown kind (the message lists the valid ones).
    """
    if kind not in CONFIG_KINDS:
        raise InvalidConfig(f"kind {kind!r} not known; valid kinds: {', '.join(CONFIG_KINDS)}")
    lo, hi = robot.JOINT_LOWER, robot.JOINT_UPPER
    if kind == "uniform":
        return rng.uniform(lo, hi, size=(n, 7))
    if kind == "low":
        return _low_configs(rng, n, table_height, band)
    if kind == "lines":
        a, b = rng.uniform(lo, hi, size=(2, n, 7))
    else:
        a, b = _low_configs(rng, 2 * n, table_height, band).reshape(2, n, 7)
    t = rng.uniform(0.0, 1.0, size=(n, 1))
    return a + t * (b - a)


def boundary_configs(
    reference: Callable[[np.ndarray], float],
    rng: np.random.Generator,
    Q_a: np.ndarray,
    Q_b: np.ndarray,
    spread: float = 0.01,
    iters: int = 14,
) -> np.ndarray:
    """Configurations at MuJoCo C's contact boundary: the hardest cases for missed contacts.

    On each segment from ``Q_a[i]`` to ``Q_b[i]`` (both (N, 7)) whose ends disagree (one free, one
    in contact under ``reference``, a function of one configuration returning the MuJoCo C
    distance), bisects ``iters`` times to the boundary, then steps a random fraction in
    ``[-spread, spread]`` of the segment along it. Agreeing segments are skipped.

    Returns:
        (M, 7) configurations, M <= N, [rad].
    """
    out = []
    for a, b in zip(np.asarray(Q_a, float), np.asarray(Q_b, float), strict=True):
        ca, cb = reference(a) < 0, reference(b) < 0
        if ca == cb:
            continue
        lo, hi = (0.0, 1.0) if not ca else (1.0, 0.0)  # lo free, hi in contact
        for _ in range(iters):
            mid = 0.5 * (lo + hi)
            if reference(a + mid * (b - a)) < 0:
                hi = mid
            else:
                lo = mid
        t = hi + rng.uniform(-spread, spread)
        out.append(np.clip(a + t * (b - a), robot.JOINT_LOWER, robot.JOINT_UPPER))
    return np.asarray(out).reshape(-1, 7)
