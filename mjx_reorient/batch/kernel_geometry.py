"""Host-side geometry and kinematics of the planning kernel (:mod:`collision_mjx`).

Everything here runs once per scene on the host (numpy, scipy, trimesh), except
:func:`chain_kinematics`, the robot's forward kinematics written out in JAX: the geom pairs
MuJoCo C checks, capsules as chains of covering spheres, convex pieces as supporting planes and
oriented bounding boxes, padded stacks of pieces, and the serial-chain model of the robot.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import trimesh
from flax import struct
from scipy.spatial import ConvexHull

from mjx_reorient.errors import InvalidConfig

__all__ = [
    "FAR",
    "checked_geom_pairs",
    "capsule_spheres",
    "polytope_planes",
    "bounding_boxes",
    "ChainModel",
    "make_chain_model",
    "chain_kinematics",
]

FAR = 1.0e3
"""Distance in [m] reported for pairs that are not checked (and for an empty scene)."""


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
