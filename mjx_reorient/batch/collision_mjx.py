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

Many scenes in one call: :func:`stack_kernels` stacks kernels of equal :class:`KernelSizes`
(``KernelSizes.covering``) along a leading scene axis, and :func:`check_config` takes a scene
index and an object index per query (vmap them with the configuration), so queries of every
scene of a run share one batch and one compiled function. The object table is the scenes' own
objects: object ``k`` is scene ``k``'s object, at rest there or carried by any query.

Host-side geometry lives in :mod:`~mjx_reorient.batch.kernel_geometry`, the distance primitives in
:mod:`~mjx_reorient.batch.distances`; MJX's own contact backend, the MuJoCo C reference and the
agreement statistics (tests and benchmarks only) in :mod:`~mjx_reorient.batch.agreement`.

Set ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`` before importing jax on a CPU (LEADS.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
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
from mjx_reorient.batch.kernel_geometry import (
    FAR,
    ChainModel,
    _geom_frame,
    _geom_local,
    _mesh_vertices,
    _pad_polytopes,
    bounding_boxes,
    capsule_spheres,
    chain_kinematics,
    checked_geom_pairs,
    make_chain_model,
    polytope_planes,
)
from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import check_pose, pose_to_matrix
from mjx_reorient.world import robot

__all__ = [
    "FAR",
    "HAND_BODIES",
    "SphereModel",
    "KernelSizes",
    "DEFAULT_SIZES",
    "SCENE_FIELDS",
    "OBJECT_FIELDS",
    "make_sphere_kernel",
    "stack_kernels",
    "n_scenes",
    "set_object_pose",
    "check_config",
    "BatchChecker",
    # re-exported from kernel_geometry (the kernel's host-side pieces)
    "checked_geom_pairs",
    "capsule_spheres",
    "polytope_planes",
    "bounding_boxes",
    "ChainModel",
    "make_chain_model",
    "chain_kinematics",
]

HAND_BODIES = ("hand", "left_finger", "right_finger")
"""Bodies that hold a carried object: never tested against it."""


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

# ---------------------------------------------------------------------------------------------
# The kernel


SCENE_FIELDS = (
    "obs_box_pos",
    "obs_box_rot",
    "obs_box_half",
    "obs_box_is_table",
    "obs_planes",
    "obs_verts",
    "obs_obb_pos",
    "obs_obb_rot",
    "obs_obb_half",
    "object_T",
    "m_sph_box",
    "m_sph_poly",
    "m_box_box",
    "m_box_poly",
    "m_sph_obj",
    "m_box_obj",
    "m_sph_held",
    "m_box_held",
    "m_held_box",
    "m_held_poly",
)
"""Fields of a :class:`SphereModel` that belong to a scene (obstacles, masks, the object's rest
pose): a stack (:func:`stack_kernels`) has a leading scene axis on them, indexed by ``scene``."""
OBJECT_FIELDS = (
    "obj_planes",
    "obj_verts",
    "obj_valid",
    "obj_obb_pos",
    "obj_obb_rot",
    "obj_obb_half",
)
"""Fields of the object's geometry: a stack has a leading axis on them, indexed by ``obj``."""
_BIG = ("obs_planes", "obs_verts", "obj_planes", "obj_verts")


def stack_kernels(kernels: Sequence[SphereModel]) -> SphereModel:
    """Stack kernels of several scenes into one :class:`SphereModel` with a leading scene axis.

    The robot fields come from the first kernel; :data:`SCENE_FIELDS` and :data:`OBJECT_FIELDS`
    get a leading axis of ``len(kernels)``. Pass the stack to :func:`check_config` with a scene
    index (and an object index) per query.

    Raises:
        InvalidConfig: no kernels, different array sizes (build them with one
            :class:`KernelSizes`, e.g. ``KernelSizes.covering``), or different robots or paddings.
    """
    kernels = list(kernels)
    if not kernels:
        raise InvalidConfig("stack_kernels: no kernels given")
    k0 = kernels[0]
    stacked = set(SCENE_FIELDS) | set(OBJECT_FIELDS)
    for i, k in enumerate(kernels[1:], 1):
        if k.kinematics != k0.kinematics:
            raise InvalidConfig(f"stack_kernels: kernel {i} uses other kinematics")
        for name in k0.__dataclass_fields__:
            a, b = getattr(k0, name), getattr(k, name)
            if name in stacked:
                if np.shape(a) != np.shape(b):
                    raise InvalidConfig(
                        f"stack_kernels: kernel {i} has {name} of shape {np.shape(b)}, kernel 0 "
                        f"{np.shape(a)}; build all with one KernelSizes (KernelSizes.covering)"
                    )
            elif name in ("padding", "self_padding", "sph_radius", "box_half", "sph_local"):
                if not np.array_equal(np.asarray(a), np.asarray(b)):
                    raise InvalidConfig(
                        f"stack_kernels: kernel {i} differs from kernel 0 in {name}"
                    )
    return k0.replace(**{f: jnp.stack([getattr(k, f) for k in kernels]) for f in sorted(stacked)})


def n_scenes(params: SphereModel) -> int | None:
    """Scenes in a stack (:func:`stack_kernels`), or None for a single scene's kernel."""
    return int(params.object_T.shape[0]) if params.object_T.ndim == 3 else None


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
        params: the kernel's arrays (:func:`make_sphere_kernel`), or a stack of several scenes'
            kernels (:func:`stack_kernels`) together with ``scene``.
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
    if scene is None:
        stack = params.replace(
            **{f: getattr(params, f)[None] for f in SCENE_FIELDS + OBJECT_FIELDS}
        )
        scene = obj = 0
    else:
        stack = params
        obj = scene if obj is None else obj
    sel = {f: getattr(stack, f)[scene] for f in SCENE_FIELDS if f not in _BIG}
    sel.update({f: getattr(stack, f)[obj] for f in OBJECT_FIELDS if f not in _BIG})
    p = stack.replace(**sel)
    n_poly, n_obj = stack.obs_planes.shape[1], stack.obj_planes.shape[1]
    # Flat (scene * pieces, planes, 4) views: one gather per refined pair, no per-query copy.
    obs_flat = stack.obs_planes.reshape((-1,) + stack.obs_planes.shape[2:])
    obj_flat = stack.obj_planes.reshape((-1,) + stack.obj_planes.shape[2:])

    def obs_pv(o):
        return stack.obs_planes[scene, o], stack.obs_verts[scene, o]

    def obj_pv(h):
        return stack.obj_planes[obj, h], stack.obj_verts[obj, h]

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
