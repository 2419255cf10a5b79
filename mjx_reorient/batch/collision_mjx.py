"""Vectorized collision checking of Panda configurations on MJX: the kernel of batched planning.

The planning kernel (:func:`check_config`) takes the body poses from the robot's kinematic chain
written out in JAX (:func:`~mjx_reorient.batch.kernel_geometry.chain_kinematics`, MuJoCo's
frames; ``mujoco.mjx.kinematics`` is the ``kinematics="mjx"`` option) and replaces MJX's contact
pipeline (whose capsule-box test misses contacts, see LEADS.md) by simple, conservative geometry built once on the host from a :class:`~mjx_reorient.world.scene.Scene`:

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
weld and parent-child filters; :func:`~mjx_reorient.batch.kernel_geometry.checked_geom_pairs`),
so "free" means the same thing as in ``mujoco.mj_collision``. Every distance is a lower bound of the true one, minus ``padding``.

Many scenes in one call: ``stack_kernels`` stacks kernels of equal ``KernelSizes``
(``KernelSizes.covering``) along a leading scene axis, and :func:`check_config` takes a scene
index and an object index per query (vmap them with the configuration), so queries of every
scene of a run share one batch and one compiled function. The object table is the scenes' own
objects: object ``k`` is scene ``k``'s object, at rest there or carried by any query.

The arrays are a :class:`~mjx_reorient.batch.kernel_model.SphereModel` (with
:func:`~mjx_reorient.batch.kernel_model.stack_kernels` and ``KernelSizes``), built by
:func:`~mjx_reorient.batch.kernel_build.make_sphere_kernel`; host-side geometry lives in
:mod:`~mjx_reorient.batch.kernel_geometry`, the distance primitives in
:mod:`~mjx_reorient.batch.distances`; MJX's own contact backend, the MuJoCo C reference and the
agreement statistics (tests and benchmarks only) in :mod:`~mjx_reorient.batch.agreement`.

Set ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`` before importing jax on a CPU (LEADS.md).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from mjx_reorient.batch.distances import (
    NEAR_BOX_PAIRS,
    NEAR_SPHERE_PAIRS,
    _masked_min,
    _move_planes,
    _move_points,
    _refine,
    _sat_box_box,
    _sat_box_poly,
    _sat_poly_poly,
    _sdf_box,
    _sdf_planes_at,
    _segment_distance,
)
from mjx_reorient.batch.kernel_geometry import FAR, chain_kinematics
from mjx_reorient.batch.kernel_model import BIG_FIELDS, OBJECT_FIELDS, SCENE_FIELDS, SphereModel
from mjx_reorient.errors import InvalidConfig
from mjx_reorient.world import robot

__all__ = ["BatchChecker", "check_config", "check_robot", "held_distance"]


def _select(params, scene, obj):
    """The stack, the scene's and object's own fields (``p``) and the indices of one query."""
    if scene is None:
        stack = params.replace(
            **{f: getattr(params, f)[None] for f in SCENE_FIELDS + OBJECT_FIELDS}
        )
        scene = obj = 0
    else:
        stack = params
        obj = scene if obj is None else obj
    sel = {f: getattr(stack, f)[scene] for f in SCENE_FIELDS if f not in BIG_FIELDS}
    sel.update({f: getattr(stack, f)[obj] for f in OBJECT_FIELDS if f not in BIG_FIELDS})
    return stack, stack.replace(**sel), scene, obj


def _pieces(stack, scene, obj):
    """Planes and vertices of obstacle polytope ``o`` / object piece ``h`` of this query."""

    def obs_pv(o):
        return stack.obs_planes[scene, o], stack.obs_verts[scene, o]

    def obj_pv(h):
        return stack.obj_planes[obj, h], stack.obj_verts[obj, h]

    return obs_pv, obj_pv


def check_config(
    params: SphereModel,
    q: jax.Array,
    finger: jax.Array | float = robot.FINGER_MAX,
    attach_T: jax.Array | None = None,
    allow_table: jax.Array | bool = False,
    scene: jax.Array | int | None = None,
    obj: jax.Array | int | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Collision test of one arm configuration (pure; jit and vmap it from outside).

    Args:
        params: the kernel's arrays (:func:`~mjx_reorient.batch.kernel_build.make_sphere_kernel`), or a stack of several scenes'
            kernels (:func:`~mjx_reorient.batch.kernel_model.stack_kernels`) together with ``scene``.
        q: (7,) arm joint angles [rad].
        finger: opening of each finger [m] (both finger joints), in [0, 0.04].
        attach_T: None (hand empty, the object rests at the scene's ``object_T``), or (4, 4) pose
            of the carried object in the tcp frame: the object then moves with the tcp and is
            tested against the table, clutter and the arm links (not the hand or fingers); the
            scene's own resting object is then not there (it is the one carried).
        allow_table: with a carried object, skip object-table tests (lifting, setting down).
        scene: () int index into a stack's scenes (None: ``params`` is one scene's kernel).
        obj: () int index of the object's geometry in a stack (default ``scene``: the scene's own
            object); the object rests at scene ``scene``'s ``object_T`` or is carried.

    Returns:
        ``(collides, signed_distance)``: bool and float32 scalars; ``signed_distance`` [m] is a
        lower bound of the smallest distance over the checked pairs minus the pair's padding
        (``padding`` or ``self_padding``; negative: penetration or within the padding), capped
        at :data:`FAR`;
        ``collides = signed_distance < 0``.
    """
    carried = None if attach_T is None else True
    sd, T = check_robot(params, q, finger, attach_T, carried, scene, obj)
    if attach_T is not None:
        sd = jnp.minimum(sd, held_distance(params, T, allow_table, scene, obj))
    sd = jnp.minimum(sd, FAR)
    return sd < 0.0, sd


def check_robot(params, q, finger, attach_T, carried, scene=None, obj=None):
    """Every term of :func:`check_config` but the carried object against the obstacles.

    ``carried`` is None (the object rests; ``attach_T`` unused) or a () bool, traced or not:
    the object is carried at ``attach_T`` when True, at rest when False. So one program serves
    empty-hand and carrying rows; :func:`held_distance` (at the returned pose) adds the rest.

    Returns:
        ``(signed_distance, T)``: the smallest distance of these terms minus their padding
        (uncapped), and the (4, 4) world pose of the object.
    """
    stack, p, scene, obj = _select(params, scene, obj)
    obs_pv, obj_pv = _pieces(stack, scene, obj)
    n_poly, n_obj = stack.obs_planes.shape[1], stack.obj_planes.shape[1]
    # Flat (scene * pieces, planes, 4) views: one gather per refined pair, no per-query copy.
    obs_flat = stack.obs_planes.reshape((-1,) + stack.obs_planes.shape[2:])
    obj_flat = stack.obj_planes.reshape((-1,) + stack.obj_planes.shape[2:])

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
    lb = _sdf_box(c[:, None], p.obs_obb_pos[None], p.obs_obb_rot[None], p.obs_obb_half[None])
    lb = jnp.where(p.m_sph_poly, lb - r[:, None], FAR)
    dists.append(
        _refine(
            lb,
            NEAR_SPHERE_PAIRS,
            lambda i: (
                _sdf_planes_at(c[i // n_poly], obs_flat, scene * n_poly + i % n_poly)
                - r[i // n_poly]
            ),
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
        return _sat_box_poly(bpos[k], brot[k], bhalf[k], *obs_pv(o))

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
    if carried is None:
        T = p.object_T
        m_sph, m_box = p.m_sph_obj, p.m_box_obj
    else:
        tcp = jnp.eye(4, dtype=jnp.float32)
        tcp = tcp.at[:3, :3].set(site_xmat[p.tcp_site].reshape(3, 3))
        tcp = tcp.at[:3, 3].set(site_xpos[p.tcp_site])
        T = tcp @ jnp.asarray(attach_T, jnp.float32)
        m_sph, m_box = p.m_sph_held, p.m_box_held
        if carried is not True:  # traced: each row carries or not
            T = jnp.where(carried, T, p.object_T)
            m_sph = jnp.where(carried, m_sph, p.m_sph_obj)
            m_box = jnp.where(carried, m_box, p.m_box_obj)
    R, t = T[:3, :3], T[:3, 3]
    c_o = (c - t) @ R  # sphere centres in the object frame
    lb = _sdf_box(c_o[:, None], p.obj_obb_pos[None], p.obj_obb_rot[None], p.obj_obb_half[None])
    lb = jnp.where(m_sph[:, None] & p.obj_valid[None], lb - r[:, None], FAR)
    dists.append(
        _refine(
            lb,
            NEAR_SPHERE_PAIRS,
            lambda i: (
                _sdf_planes_at(c_o[i // n_obj], obj_flat, obj * n_obj + i % n_obj) - r[i // n_obj]
            ),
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
        return _sat_box_poly(bpos_o[k], brot_o[k], bhalf[k], *obj_pv(h))

    dists.append(_refine(lb, NEAR_BOX_PAIRS, box_obj))
    sd = jnp.minimum(
        jnp.min(jnp.stack(dists)) - p.padding, jnp.min(jnp.stack(self_d)) - p.self_padding
    )
    return sd, T


def held_distance(params, T, allow_table=False, scene=None, obj=None):
    """The carried object's pieces at world pose ``T`` (4, 4) against the obstacles.

    Returns the smallest distance lower bound minus ``padding`` (uncapped); with
    :func:`check_robot` it completes :func:`check_config` of a carrying configuration
    (the minimum of the two is its signed distance before the cap at :data:`FAR`).
    """
    stack, p, scene, obj = _select(params, scene, obj)
    obs_pv, obj_pv = _pieces(stack, scene, obj)
    n_poly = stack.obs_planes.shape[1]
    R, t = T[:3, :3], T[:3, 3]
    dists = []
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
        return _sat_box_poly(pos, rot, p.obs_box_half[b], *obj_pv(h))

    dists.append(_refine(lb, NEAR_BOX_PAIRS, held_box))
    lb = _sat_box_box(
        hpos[:, None], hrot[:, None], hhalf[:, None],
        p.obs_obb_pos[None], p.obs_obb_rot[None], p.obs_obb_half[None],
    )  # fmt: skip
    lb = jnp.where(p.m_held_poly[None] & p.obj_valid[:, None], lb, FAR)

    def held_poly(i):
        h, o = i // n_poly, i % n_poly
        pl, vt = obj_pv(h)
        return _sat_poly_poly(_move_planes(pl, T), _move_points(vt, T), *obs_pv(o))

    dists.append(_refine(lb, NEAR_BOX_PAIRS, held_poly))
    return jnp.min(jnp.stack(dists)) - p.padding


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
