"""The grasp planner (GP): antipodal parallel-jaw grasps for the Franka Hand, per object and posed.

The paper's GP is graspnet with pretrained weights; here :class:`AntipodalGraspPlanner` computes
grasps analytically behind the small :class:`GraspPlanner` interface, which a learned network can
implement later. Grasps are computed once per object in the object frame and cached; for an
object pose they are carried along (``g = T(p) g_obj``, the paper's ``g_j = p_j p_i^-1 g_i``,
:func:`transfer`) and the ones whose hand would hit the table, the clutter or the object are
removed (:func:`posed_grasps`).

A grasp is the world (or object) transform of the ``tcp`` site, shape (4, 4): hand y axis along
the contact line, hand z axis the approach direction (out of the palm), origin at the grasp
centre. The hand's geometry (palm box, finger pads, tcp offset) is taken from ``panda.xml``:
every collision check places the model's own hand subtree on a free joint.

Sampling works on the object's convex collision pieces (``obj.hulls``), the geometry MuJoCo
simulates and collides; for library objects they are the object's surface. A surface point is
kept only if it lies on the outside of the union of pieces; the ray from it along its inward
normal is intersected with the pieces exactly (half-space slabs), and the ray's exit from the
union is the opposite contact. Quality is ``h in (0, 1]``: the friction margin of the worse
contact times a penalty on the distance between the contact line and the centre of mass.
"""

from __future__ import annotations

import abc
import dataclasses
import hashlib
from collections import OrderedDict
from dataclasses import dataclass
from functools import cache

import mujoco
import numpy as np
import trimesh

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import check_pose, invert, pose_to_matrix
from mjx_reorient.world import objects as objlib
from mjx_reorient.world import robot

__all__ = [
    "GraspConfig",
    "GraspSet",
    "GraspPlanner",
    "AntipodalGraspPlanner",
    "HandGeometry",
    "HandChecker",
    "hand_geometry",
    "object_grasps",
    "posed_grasps",
    "transfer",
    "tcp_to_hand",
]

_EPS = 1e-5
"""Offset in [m] used to tell a surface point's inside from its outside."""


# ---------------------------------------------------------------------------------------------
# Hand geometry (from panda.xml)


@dataclass(frozen=True)
class HandGeometry:
    """Dimensions of the Franka Hand as modelled in ``panda.xml``, in the hand frame, in [m]."""

    tcp_in_hand: np.ndarray
    """Transform of the tcp site in the hand body frame, shape (4, 4)."""
    tip_reach: float
    """How far the fingertips reach past the tcp along the approach axis."""
    pad_length: float
    """Length of a finger pad along the approach axis."""
    pad_half_width: float
    """Half extent of a finger pad along hand x (across the contact line)."""
    palm_to_tcp: float
    """Distance along the approach axis from the palm's front face to the tcp."""
    pad_thickness: float
    """Thickness of a finger along hand y (the closing direction)."""


@cache
def hand_geometry() -> HandGeometry:
    """The hand's dimensions, read from the compiled robot model (cached)."""
    m = robot.load_model()
    d = mujoco.MjData(m)
    d.qpos[robot.finger_qpos_ids(m)] = 0.0
    mujoco.mj_kinematics(m, d)
    hand = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hand")
    t_hand = np.eye(4)
    t_hand[:3, :3], t_hand[:3, 3] = d.xmat[hand].reshape(3, 3), d.xpos[hand]
    inv = invert(t_hand)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)
    t_site = np.eye(4)
    t_site[:3, :3], t_site[:3, 3] = d.site_xmat[site].reshape(3, 3), d.site_xpos[site]
    tcp_in_hand = inv @ t_site

    def z_range(body_name):
        """Extent along hand z of the group-3 box geoms of one body (boxes aligned to the hand)."""
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body_name)
        lo, hi, half_x, half_y = np.inf, -np.inf, 0.0, 0.0
        for g in np.flatnonzero((m.geom_bodyid == b) & (m.geom_group == robot.COLLISION_GROUP)):
            c = (inv @ np.append(d.geom_xpos[g], 1.0))[:3]
            r = inv[:3, :3] @ d.geom_xmat[g].reshape(3, 3)
            ext = np.abs(r) @ m.geom_size[g]  # box half extents along the hand axes
            lo, hi = min(lo, c[2] - ext[2]), max(hi, c[2] + ext[2])
            half_x, half_y = max(half_x, ext[0]), max(half_y, ext[1])
        return lo, hi, half_x, half_y

    pad_lo, pad_hi, pad_hx, pad_hy = z_range("left_finger")
    _, palm_hi, _, _ = z_range("hand")
    tcp_z = tcp_in_hand[2, 3]
    return HandGeometry(
        tcp_in_hand=tcp_in_hand,
        tip_reach=float(pad_hi - tcp_z),
        pad_length=float(pad_hi - pad_lo),
        pad_half_width=float(pad_hx),
        palm_to_tcp=float(tcp_z - palm_hi),
        pad_thickness=float(2.0 * pad_hy),
    )


def tcp_to_hand(tcp: np.ndarray) -> np.ndarray:
    """Hand body transforms of tcp transforms, shapes (..., 4, 4)."""
    return np.asarray(tcp) @ invert(hand_geometry().tcp_in_hand)


# ---------------------------------------------------------------------------------------------
# Configuration and results


@dataclass(frozen=True)
class GraspConfig:
    """Settings of the antipodal grasp planner and of the posed-grasp filter."""

    n_surface_samples: int = 1000
    """Surface points sampled (area-weighted) on the object."""
    n_rays: int = 3
    """Rays cast inwards per surface point: along the inward normal, then random directions
    inside the friction cone (these find the grasps across slanted faces, e.g. cones)."""
    mu: float = 1.0
    """Friction coefficient; the friction cone's half angle is ``arctan(mu)``. The scene's objects
    have sliding friction 1.0 and the finger pads 1.2 (MuJoCo uses the larger); the quality
    threshold ``alpha`` keeps a margin inside this cone."""
    n_approach: int = 8
    """Approach directions per contact pair, evenly spaced about the contact line."""
    max_opening: float = robot.MAX_OPENING
    """Largest gap between the finger pads in [m] (the Panda hand: 0.08)."""
    clearance: float = 0.005
    """Extra opening per finger in [m] beyond half the contact width just before closing;
    widest grasp = ``max_opening - 2 * clearance``."""
    approach_opening: float = robot.FINGER_MAX
    """Finger joint value in [m] on the approach (the executor moves with open fingers); at the
    grasp the fingers are checked from this down to half the width plus ``clearance``."""
    min_width: float = 0.004
    """Narrowest accepted object width at the contacts in [m]."""
    finger_depth: float = 0.010
    """How far the fingertips reach past the contact line in [m]. At the model's value of the
    tcp (10 mm above the tips) the tcp sits on the contact line; must be in (0, pad length)."""
    alpha: float = 0.5
    """The paper's quality threshold: only grasps with ``h > alpha`` are kept."""
    com_weight: float = 0.3
    """Largest fraction of quality lost for a contact line far from the centre of mass."""
    com_scale: float = 0.05
    """Distance in [m] of the contact line from the centre of mass at which that loss is full."""
    max_grasps: int = 200
    """Most grasps kept per object."""
    nms_distance: float = 0.01
    """A grasp within this tcp distance [m] and :attr:`nms_angle` of a better one is dropped."""
    nms_angle: float = 0.3
    """Rotation angle [rad] of the non-maximum suppression above."""
    hand_margin: float = 0.002
    """Collision margin in [m] between the hand and the table or clutter."""
    object_margin: float = 0.0005
    """Collision margin in [m] between the hand and the grasped object; the object may rise at
    most ``clearance - object_margin`` above a contact within a pad's footprint."""
    pregrasp_distance: float = 0.05
    """Length in [m] of the straight approach, back along the approach axis, that must be free."""
    approach_steps: int = 4
    """Hand poses checked on the approach, from the grasp to the pre-grasp inclusive."""
    min_tcp_height: float = 0.005
    """Posed grasps whose tcp is lower than this above the table top [m] are dropped."""
    seed: int = 0
    """Seed of the surface sampling."""

    def __post_init__(self):
        ints = {
            "n_surface_samples": 1,
            "n_rays": 1,
            "n_approach": 1,
            "max_grasps": 1,
            "approach_steps": 1,
        }
        for name, lo in ints.items():
            v = getattr(self, name)
            if int(v) != v or v < lo:
                raise InvalidConfig(f"GraspConfig.{name} must be an integer >= {lo}, got {v}")
        pos = ("mu", "max_opening", "finger_depth", "com_scale", "nms_angle")
        for name in pos:
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0:
                raise InvalidConfig(f"GraspConfig.{name} must be a positive number, got {v}")
        nonneg = (
            "clearance",
            "min_width",
            "nms_distance",
            "hand_margin",
            "object_margin",
            "pregrasp_distance",
            "min_tcp_height",
        )
        for name in nonneg:
            v = float(getattr(self, name))
            if not np.isfinite(v) or v < 0:
                raise InvalidConfig(f"GraspConfig.{name} must be a number >= 0, got {v}")
        if not 0.0 <= self.alpha < 1.0:
            raise InvalidConfig(f"GraspConfig.alpha must be in [0, 1), got {self.alpha}")
        if not 0.0 <= self.com_weight < 1.0:
            raise InvalidConfig(f"GraspConfig.com_weight must be in [0, 1), got {self.com_weight}")
        if self.max_opening > robot.MAX_OPENING + 1e-12:
            raise InvalidConfig(
                f"GraspConfig.max_opening {self.max_opening} exceeds the hand's {robot.MAX_OPENING} m"
            )
        if self.max_width <= self.min_width:
            raise InvalidConfig(
                f"GraspConfig: max_opening - 2 * clearance = {self.max_width:.4f} m leaves no "
                f"widths above min_width = {self.min_width} m"
            )
        if self.clearance <= self.object_margin:
            raise InvalidConfig(
                f"GraspConfig.clearance ({self.clearance}) must exceed object_margin "
                f"({self.object_margin}), or every grasp touches the object"
            )
        if not 0 < self.approach_opening <= robot.FINGER_MAX:
            raise InvalidConfig(
                f"GraspConfig.approach_opening must be in (0, {robot.FINGER_MAX}], "
                f"got {self.approach_opening}"
            )

    @property
    def max_width(self) -> float:
        """Widest accepted object width at the contacts in [m]."""
        return self.max_opening - 2.0 * self.clearance

    @property
    def cone_half_angle(self) -> float:
        """Half angle of the friction cone in [rad]."""
        return float(np.arctan(self.mu))


@dataclass(frozen=True)
class GraspSet:
    """Grasps sorted by quality, best first (``G`` grasps; ``G`` may be 0)."""

    tcp: np.ndarray
    """tcp transforms, shape (G, 4, 4), [m]; object frame for object grasps, world when posed."""
    width: np.ndarray
    """Object width between the two contacts in [m], shape (G,)."""
    quality: np.ndarray
    """Grasp quality ``h`` in (0, 1], shape (G,), non-increasing."""
    contacts: np.ndarray
    """The two contact points, shape (G, 2, 3), [m], in the frame of ``tcp``."""
    index: np.ndarray
    """Row of each grasp in the object's grasp set, shape (G,) int (identity for object grasps)."""

    def __len__(self) -> int:
        return int(self.tcp.shape[0])

    @property
    def approach(self) -> np.ndarray:
        """Approach directions (hand z), shape (G, 3)."""
        return self.tcp[:, :3, 2]

    @property
    def opening(self) -> np.ndarray:
        """Finger joint value in [m] that opens the pads to the width, shape (G,)."""
        return self.width / 2.0

    def take(self, rows) -> GraspSet:
        """The grasps at ``rows`` (an index array or a boolean mask), in that order."""
        rows = np.asarray(rows)
        return GraspSet(
            tcp=self.tcp[rows],
            width=self.width[rows],
            quality=self.quality[rows],
            contacts=self.contacts[rows],
            index=self.index[rows],
        )

    def transformed(self, t: np.ndarray) -> GraspSet:
        """The grasps moved by a rigid transform ``t`` (4, 4): ``tcp -> t @ tcp``."""
        t = np.asarray(t, dtype=float)
        return GraspSet(
            tcp=t @ self.tcp,
            width=self.width.copy(),
            quality=self.quality.copy(),
            contacts=self.contacts @ t[:3, :3].T + t[:3, 3],
            index=self.index.copy(),
        )

    def pregrasp(self, distance: float) -> np.ndarray:
        """tcp transforms ``distance`` [m] back along each approach axis, shape (G, 4, 4)."""
        out = self.tcp.copy()
        out[:, :3, 3] -= distance * self.approach
        return out

    @staticmethod
    def empty() -> GraspSet:
        """A set with no grasps."""
        return GraspSet(
            np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0), np.zeros((0, 2, 3)), np.zeros(0, int)
        )


def transfer(tcp_i: np.ndarray, pose_i: np.ndarray, pose_j: np.ndarray) -> np.ndarray:
    """The paper's ``g_j = p_j p_i^-1 g_i``: grasps held on an object moved from pose i to pose j.

    Args:
        tcp_i: world tcp transforms at object pose ``pose_i``, shape (..., 4, 4).
        pose_i: (7,) object pose the grasps were taken at.
        pose_j: (7,) object pose to carry them to.

    Returns:
        World tcp transforms at ``pose_j``, shape (..., 4, 4).
    """
    ti = pose_to_matrix(check_pose(pose_i, "pose_i"))
    tj = pose_to_matrix(check_pose(pose_j, "pose_j"))
    return tj @ invert(ti) @ np.asarray(tcp_i, dtype=float)


# ---------------------------------------------------------------------------------------------
# Hand collision checking (MuJoCo C, hand subtree of panda.xml on a free joint)


def _attach_hand(spec: mujoco.MjSpec) -> None:
    """Add a free body ``grasp_hand`` carrying the model's hand and fingers (prefix ``gh_``).

    A free joint, not a mocap body: MuJoCo never collides a mocap body's own geoms with the
    world's (both count as static), so a mocap palm would pass through the table unnoticed.
    """
    src = robot.load_spec()
    base = spec.worldbody.add_body(name="grasp_hand")
    base.add_freejoint(name="grasp_hand_free")
    frame = base.add_frame()
    hand = frame.attach_body(src.body("hand"), "gh_", "")
    hand.pos = [0.0, 0.0, 0.0]
    hand.quat = [1.0, 0.0, 0.0, 0.0]


class HandChecker:
    """Collision queries of the free-floating hand against fixed obstacles and one object.

    The model holds the hand of ``panda.xml`` (palm and finger pads, collision group 3) on a free
    joint, the table and clutter of a problem (if given) and the object on a mocap body. Only
    hand-obstacle pairs are tested; only kinematics and collision are ever run. Build once per scene and object
    (:func:`posed_grasps` caches them).

    Args:
        obj: the object.
        problem: the scene's problem (table, clutter), or None for the object alone.
        margin: collision margin in [m] of the table and clutter (MuJoCo uses the larger margin
            of a pair; the hand's own geoms get none).
        object_margin: collision margin in [m] of the object.
    """

    def __init__(
        self,
        obj: objlib.ObjectModel,
        problem=None,
        margin: float = 0.002,
        object_margin: float = 0.0005,
    ):
        if problem is not None:
            from mjx_reorient.world import scene as scenelib

            spec = scenelib.build_spec(dataclasses.replace(problem, obj=obj))
            for el in list(spec.excludes) + list(spec.equalities) + list(spec.actuators):
                spec.delete(el)
            spec.delete(spec.body("link0"))
            spec.delete(spec.body(scenelib.OBJECT_BODY))
        else:
            spec = robot.load_spec()
            for el in list(spec.excludes) + list(spec.equalities) + list(spec.actuators):
                spec.delete(el)
            for key in list(spec.keys):
                spec.delete(key)
            spec.delete(spec.body("link0"))
        body = objlib.add_object_to_spec(
            spec, obj, "grasp_object", [0, 0, 0, 1, 0, 0, 0], free=False, visual=False
        )
        body.mocap = True
        _attach_hand(spec)
        hand_bodies = {"gh_hand", "gh_left_finger", "gh_right_finger"}
        for g in spec.geoms:
            if g.contype == 0 and g.conaffinity == 0:
                continue
            if g.parent.name in hand_bodies:
                g.contype, g.conaffinity, g.margin = 1, 0, 0.0
            else:
                g.contype, g.conaffinity = 0, 1
                g.margin = object_margin if g.parent.name == "grasp_object" else margin
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.finger_qpos = np.array(
            [m.jnt_qposadr[m.joint(f"gh_{n}").id] for n in robot.FINGER_JOINTS], dtype=int
        )
        self.hand_qpos = int(m.jnt_qposadr[m.joint("grasp_hand_free").id])
        self.object_mocap = int(m.body_mocapid[m.body("grasp_object").id])
        self.margin = margin
        self.object_margin = object_margin
        self.table_height = None if problem is None else float(problem.table.height)

    def set_object_pose(self, pose: np.ndarray) -> None:
        """Place the object at ``pose`` (7,)."""
        p = check_pose(pose, "object pose")
        self.data.mocap_pos[self.object_mocap] = p[:3]
        self.data.mocap_quat[self.object_mocap] = p[3:]

    def collides(self, tcp: np.ndarray, opening) -> np.ndarray:
        """Whether the hand touches anything (within the margins), per grasp.

        Args:
            tcp: tcp transforms in the world, shape (N, 4, 4).
            opening: finger joint value (half the pad gap) in [m], shape (N,) or scalar;
                clipped to the finger's range.

        Returns:
            Boolean array (N,).
        """
        pos, quat = self._hand_poses(tcp)
        n = pos.shape[0]
        return self._collide(pos, quat, np.broadcast_to(np.asarray(opening, float), (n,)))

    def _hand_poses(self, tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        hand = tcp_to_hand(np.asarray(tcp, dtype=float).reshape(-1, 4, 4))
        quat = np.empty((hand.shape[0], 4))
        for i in range(hand.shape[0]):
            mujoco.mju_mat2Quat(quat[i], hand[i, :3, :3].reshape(-1))
        return hand[:, :3, 3].copy(), quat

    def _collide(self, pos: np.ndarray, quat: np.ndarray, opening: np.ndarray) -> np.ndarray:
        m, d = self.model, self.data
        opening = np.clip(opening, 0.0, robot.FINGER_MAX)
        hit = np.zeros(pos.shape[0], dtype=bool)
        fq, hq = self.finger_qpos, self.hand_qpos
        for i in range(pos.shape[0]):
            d.qpos[hq : hq + 3] = pos[i]
            d.qpos[hq + 3 : hq + 7] = quat[i]
            d.qpos[fq] = opening[i]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            hit[i] = d.ncon > 0
        return hit

    def approach_free(
        self,
        tcp: np.ndarray,
        opening: np.ndarray,
        approach_opening: float,
        distance: float,
        steps: int,
    ) -> np.ndarray:
        """Whether the hand can approach and close on each grasp without touching anything.

        Checked, in this order, with an early exit per grasp: the grasp with the fingers at
        ``opening``; the grasp with the fingers opened step by step (no step wider than a
        finger's thickness) to ``approach_opening``; ``steps - 1`` poses back along the approach
        axis to ``distance`` with the fingers at ``approach_opening``.

        Args:
            tcp: grasps, shape (N, 4, 4).
            opening: finger joint values in [m] just before closing, shape (N,).
            approach_opening: finger joint value in [m] on the approach (at least ``opening``).
            distance: length of the approach in [m].
            steps: poses on the approach, grasp and pre-grasp included.

        Returns:
            Boolean array (N,): True where every checked pose is collision-free.
        """
        tcp = np.asarray(tcp, dtype=float).reshape(-1, 4, 4)
        n = tcp.shape[0]
        opening = np.broadcast_to(np.asarray(opening, float), (n,))
        wide = np.maximum(opening, approach_opening)
        span = float((wide - opening).max(initial=0.0))
        levels = int(np.ceil(span / hand_geometry().pad_thickness)) + 1
        checks = [(0.0, f) for f in np.linspace(0.0, 1.0, levels)]
        if steps > 1 and distance > 0:
            checks += [(off, 1.0) for off in np.linspace(0.0, distance, steps)[1:]]
        pos, quat = self._hand_poses(tcp)
        approach = tcp[:, :3, 2]
        ok = np.ones(n, dtype=bool)
        for off, frac in checks:
            rows = np.flatnonzero(ok)
            if rows.size == 0:
                break
            width = opening[rows] + frac * (wide[rows] - opening[rows])
            ok[rows] = ~self._collide(pos[rows] - off * approach[rows], quat[rows], width)
        return ok


# ---------------------------------------------------------------------------------------------
# Antipodal sampling on the union of convex pieces


def _planes(obj: objlib.ObjectModel) -> tuple[np.ndarray, np.ndarray]:
    """Face planes of every piece, padded: normals (P, F, 3), offsets (P, F); inside: n.x <= d."""
    hulls = obj.hulls
    f = max(len(h.faces) for h in hulls)
    normals = np.zeros((len(hulls), f, 3))
    offsets = np.ones((len(hulls), f))  # padding planes 0.x <= 1 hold everywhere
    for k, h in enumerate(hulls):
        n = np.asarray(h.face_normals)
        normals[k, : len(n)] = n
        offsets[k, : len(n)] = np.einsum("ij,ij->i", n, np.asarray(h.triangles_center))
    return normals, offsets


def _inside_any(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Whether points (N, 3) lie strictly inside at least one piece, (N,)."""
    s = np.einsum("pfk,nk->npf", normals, points) - offsets[None]
    return np.any(s.max(axis=2) < 0.0, axis=1)


def _ray_exit(origins, dirs, normals, offsets):
    """Where rays starting inside the union of pieces leave it.

    Args:
        origins, dirs: (R, 3) ray starts (on the surface) and unit directions (inwards).

    Returns:
        ``t`` (R,) distance to the exit in [m] (0 where the ray does not enter) and the exit
        face's outward normal (R, 3).
    """
    r = origins.shape[0]
    denom = np.einsum("pfk,rk->rpf", normals, dirs)
    num = offsets[None] - np.einsum("pfk,rk->rpf", normals, origins)
    with np.errstate(divide="ignore", invalid="ignore"):
        tt = num / denom
    exit_t = np.where(denom > 1e-12, tt, np.inf)
    entry_t = np.where(denom < -1e-12, tt, -np.inf)
    parallel_out = (np.abs(denom) <= 1e-12) & (num < 0)
    t_out = exit_t.min(axis=2)
    t_in = entry_t.max(axis=2)
    face = exit_t.argmin(axis=2)
    valid = (t_in <= t_out) & ~parallel_out.any(axis=2) & (t_out > 0)
    # Walk through overlapping / touching pieces: the exit is the end of the connected run of
    # intervals that contains t = 0.
    reach = np.zeros(r)
    for _ in range(normals.shape[0]):
        cont = valid & (t_in <= reach[:, None] + _EPS) & (t_out > reach[:, None])
        new = np.where(cont, t_out, reach[:, None]).max(axis=1)
        if np.all(new == reach):
            break
        reach = new
    hit_piece = np.argmax(np.where(valid, np.abs(t_out - reach[:, None]) < 1e-12, False), axis=1)
    hit_face = face[np.arange(r), hit_piece]
    return reach, normals[hit_piece, hit_face]


def _cone_directions(axis: np.ndarray, theta: float, k: int, rng) -> np.ndarray:
    """``k`` unit directions per axis (N, 3): the axis, then uniform in the cone of half angle
    ``theta`` about it; shape (N * k, 3), the k directions of one axis consecutive."""
    n = axis.shape[0]
    out = np.repeat(axis[:, None], k, axis=1)
    if k > 1:
        helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        u = np.cross(axis, helper)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        v = np.cross(axis, u)
        cos_a = rng.uniform(np.cos(theta), 1.0, size=(n, k - 1))
        sin_a = np.sqrt(1.0 - cos_a**2)
        phi = rng.uniform(0.0, 2.0 * np.pi, size=(n, k - 1))
        out[:, 1:] = (
            cos_a[..., None] * axis[:, None]
            + (sin_a * np.cos(phi))[..., None] * u[:, None]
            + (sin_a * np.sin(phi))[..., None] * v[:, None]
        )
    return out.reshape(-1, 3)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0))


def _fingerprint(obj: objlib.ObjectModel) -> str:
    h = hashlib.sha1(str(obj.name).encode())
    for hull in obj.hulls:
        h.update(np.ascontiguousarray(hull.vertices, dtype=np.float64).tobytes())
    h.update(np.asarray(obj.com, dtype=np.float64).tobytes())
    return h.hexdigest()


def _antipodal_candidates(obj: objlib.ObjectModel, cfg: GraspConfig):
    """Contact pairs and grasp frames before collision checks, sorted by quality.

    Returns tcp (C, 4, 4), width (C,), quality (C,), contacts (C, 2, 3), in the object frame.
    """
    normals, offsets = _planes(obj)
    surface = trimesh.util.concatenate(list(obj.hulls))
    pts, face = trimesh.sample.sample_surface(surface, cfg.n_surface_samples, seed=cfg.seed)
    pts = np.asarray(pts)
    n1 = np.asarray(surface.face_normals)[face]
    # On the outside of the union (not on a face buried in, or shared with, another piece).
    outside = ~_inside_any(pts + _EPS * n1, normals, offsets)
    pts, n1 = pts[outside], n1[outside]
    theta = cfg.cone_half_angle
    d = _cone_directions(-n1, theta, cfg.n_rays, np.random.default_rng([cfg.seed, 1]))
    pts = np.repeat(pts, cfg.n_rays, axis=0)
    n1 = np.repeat(n1, cfg.n_rays, axis=0)
    t, n2 = _ray_exit(pts, d, normals, offsets)
    p2 = pts + t[:, None] * d
    a1 = _angle(d, -n1)
    a2 = _angle(d, n2)
    worst = np.maximum(a1, a2)
    keep = (t >= cfg.min_width) & (t <= cfg.max_width) & (worst < theta)
    pts, p2, d, t, worst = pts[keep], p2[keep], d[keep], t[keep], worst[keep]
    mid = 0.5 * (pts + p2)
    off = np.asarray(obj.com) - mid
    dist_com = np.linalg.norm(off - np.einsum("ij,ij->i", off, d)[:, None] * d, axis=1)
    friction = np.maximum(1.0 - (worst / theta) ** 2, 1e-3)
    quality = friction * (1.0 - cfg.com_weight * np.minimum(dist_com / cfg.com_scale, 1.0))
    good = quality > cfg.alpha
    pts, p2, d, t, mid, quality = pts[good], p2[good], d[good], t[good], mid[good], quality[good]
    # Approach directions perpendicular to the contact line, starting from the object axis most
    # perpendicular to it (so boxes get axis-aligned approaches).
    ref = np.eye(3)[np.argmin(np.abs(d), axis=1)]
    e1 = ref - np.einsum("ij,ij->i", ref, d)[:, None] * d
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(d, e1)
    phi = 2.0 * np.pi * np.arange(cfg.n_approach) / cfg.n_approach
    z = np.cos(phi)[None, :, None] * e1[:, None] + np.sin(phi)[None, :, None] * e2[:, None]
    y = np.broadcast_to(d[:, None], z.shape)
    x = np.cross(y, z)
    k = cfg.n_approach
    tcp = np.zeros((len(d), k, 4, 4))
    tcp[..., :3, 0], tcp[..., :3, 1], tcp[..., :3, 2] = x, y, z
    shift = cfg.finger_depth - hand_geometry().tip_reach
    tcp[..., :3, 3] = mid[:, None] + shift * z
    tcp[..., 3, 3] = 1.0
    contacts = np.stack([pts, p2], axis=1)
    tcp = tcp.reshape(-1, 4, 4)
    width = np.repeat(t, k)
    quality = np.repeat(quality, k)
    contacts = np.repeat(contacts, k, axis=0)
    order = np.argsort(-quality, kind="stable")
    return tcp[order], width[order], quality[order], contacts[order]


# ---------------------------------------------------------------------------------------------
# Planners


class GraspPlanner(abc.ABC):
    """Interface of a grasp planner: grasps of an object in its own frame, best first."""

    @abc.abstractmethod
    def object_grasps(self, obj: objlib.ObjectModel) -> GraspSet:
        """Grasps of ``obj`` in the object frame, sorted by quality (descending)."""


_OBJECT_CACHE: OrderedDict[tuple, GraspSet] = OrderedDict()
_OBJECT_CACHE_SIZE = 256
_CHECKER_CACHE: OrderedDict[tuple, tuple] = OrderedDict()
_CHECKER_CACHE_SIZE = 8


def _object_checker(obj: objlib.ObjectModel, cfg: GraspConfig) -> HandChecker:
    key = ("object", _fingerprint(obj), cfg.hand_margin, cfg.object_margin)
    hit = _CHECKER_CACHE.get(key)
    if hit is None:
        hit = (None, HandChecker(obj, None, cfg.hand_margin, cfg.object_margin))
        _CHECKER_CACHE[key] = hit
        while len(_CHECKER_CACHE) > _CHECKER_CACHE_SIZE:
            _CHECKER_CACHE.popitem(last=False)
    _CHECKER_CACHE.move_to_end(key)
    return hit[1]


class AntipodalGraspPlanner(GraspPlanner):
    """Analytic antipodal grasps for the Panda hand (see the module docstring).

    Args:
        config: planner settings; default :class:`GraspConfig()`.
    """

    def __init__(self, config: GraspConfig | None = None):
        self.config = config or GraspConfig()
        if not isinstance(self.config, GraspConfig):
            raise InvalidConfig(f"config: expected a GraspConfig, got {type(config).__name__}")

    def object_grasps(self, obj: objlib.ObjectModel) -> GraspSet:
        """Antipodal grasps of ``obj`` in its frame, best first; cached per object and config.

        Every grasp's contacts are antipodal within the friction cone, its width is at most
        ``config.max_width``, its quality exceeds ``config.alpha``, and the hand (fingers at
        half the width plus ``clearance``, with ``hand_margin``) is free of the object at the
        grasp and along the straight approach. Treat the returned arrays as read-only.
        """
        if not isinstance(obj, objlib.ObjectModel):
            raise InvalidConfig(f"obj: expected an ObjectModel, got {type(obj).__name__}")
        cfg = self.config
        key = (_fingerprint(obj), cfg)
        hit = _OBJECT_CACHE.get(key)
        if hit is not None:
            _OBJECT_CACHE.move_to_end(key)
            return hit
        result = self._compute(obj)
        for arr in (result.tcp, result.width, result.quality, result.contacts, result.index):
            arr.flags.writeable = False
        _OBJECT_CACHE[key] = result
        while len(_OBJECT_CACHE) > _OBJECT_CACHE_SIZE:
            _OBJECT_CACHE.popitem(last=False)
        return result

    def _compute(self, obj: objlib.ObjectModel) -> GraspSet:
        cfg = self.config
        tcp, width, quality, contacts = _antipodal_candidates(obj, cfg)
        if len(tcp) == 0:
            return GraspSet.empty()
        checker = _object_checker(obj, cfg)
        checker.set_object_pose([0, 0, 0, 1, 0, 0, 0])
        opening = width / 2.0 + cfg.clearance
        # Greedy non-maximum suppression over collision-free grasps, in quality order. Chunk by
        # chunk: candidates near an already kept grasp are skipped, the rest are collision
        # checked in one batch, then suppressed among themselves in order.
        chosen: list[int] = []
        kept_pos = np.zeros((cfg.max_grasps, 3))
        kept_rot = np.zeros((cfg.max_grasps, 3, 3))
        cos_lim = np.cos(cfg.nms_angle)

        def suppressed(i: int) -> bool:
            k = len(chosen)
            if k == 0:
                return False
            near = np.flatnonzero(
                np.linalg.norm(kept_pos[:k] - tcp[i, :3, 3], axis=1) < cfg.nms_distance
            )
            if near.size == 0:
                return False
            tr = np.einsum("nij,ij->n", kept_rot[near], tcp[i, :3, :3])
            return bool(np.any((tr - 1.0) / 2.0 > cos_lim))

        chunk = 64
        for start in range(0, len(tcp), chunk):
            rows = np.array(
                [i for i in range(start, min(start + chunk, len(tcp))) if not suppressed(i)]
            )
            if rows.size == 0:
                continue
            free = checker.approach_free(
                tcp[rows],
                opening[rows],
                cfg.approach_opening,
                cfg.pregrasp_distance,
                cfg.approach_steps,
            )
            for i in rows[free]:
                if len(chosen) >= cfg.max_grasps:
                    break
                if suppressed(i):
                    continue
                k = len(chosen)
                kept_pos[k], kept_rot[k] = tcp[i, :3, 3], tcp[i, :3, :3]
                chosen.append(int(i))
            if len(chosen) >= cfg.max_grasps:
                break
        idx = np.asarray(chosen, dtype=int)  # increasing, so still sorted by quality
        return GraspSet(
            tcp=tcp[idx].copy(),
            width=width[idx].copy(),
            quality=quality[idx].copy(),
            contacts=contacts[idx].copy(),
            index=np.arange(len(idx)),
        )


def object_grasps(obj: objlib.ObjectModel, config: GraspConfig | None = None) -> GraspSet:
    """Shorthand for ``AntipodalGraspPlanner(config).object_grasps(obj)`` (cached)."""
    return AntipodalGraspPlanner(config).object_grasps(obj)


def _scene_checker(problem, obj: objlib.ObjectModel, cfg: GraspConfig) -> HandChecker:
    key = (id(problem), _fingerprint(obj), cfg.hand_margin, cfg.object_margin)
    hit = _CHECKER_CACHE.get(key)
    if hit is None or hit[0] is not problem:
        hit = (
            problem,
            HandChecker(obj, problem, cfg.hand_margin, cfg.object_margin),
        )  # keeps the problem alive, so ids stay unique
        _CHECKER_CACHE[key] = hit
        while len(_CHECKER_CACHE) > _CHECKER_CACHE_SIZE:
            _CHECKER_CACHE.popitem(last=False)
    _CHECKER_CACHE.move_to_end(key)
    return hit[1]


def posed_grasps(
    scene_or_problem,
    obj: objlib.ObjectModel | None,
    pose: np.ndarray,
    grasps: GraspSet,
    config: GraspConfig | None = None,
) -> GraspSet:
    """The object's grasps carried to ``pose``, minus those the hand cannot take there.

    World tcp ``= T(pose) @ tcp_obj``. A grasp is dropped if its tcp is less than
    ``config.min_tcp_height`` above the table top, or if the hand (fingers at half the width plus
    ``clearance``, geoms padded by ``hand_margin``) touches the table, the clutter or the object
    at the grasp or at any of ``approach_steps`` poses back to ``pregrasp_distance``. All grasps
    are checked in one batch against a hand-and-obstacles model built once per scene and object.

    Args:
        scene_or_problem: a :class:`~mjx_reorient.world.scene.Scene` or a
            :class:`~mjx_reorient.world.problem.Problem` (its table and clutter are the obstacles).
        obj: the object the grasps belong to; None means the problem's object.
        pose: (7,) object pose in the world.
        grasps: the object's grasps in its frame (from :meth:`GraspPlanner.object_grasps`).
        config: filter settings (margin, clearance, approach); default :class:`GraspConfig()`.

    Returns:
        World grasps in the order of ``grasps`` (so still by quality); ``index`` gives each one's
        row in ``grasps``.
    """
    cfg = config or GraspConfig()
    problem = getattr(scene_or_problem, "problem", scene_or_problem)
    if not hasattr(problem, "table") or not hasattr(problem, "clutter"):
        raise InvalidConfig(
            f"scene_or_problem: expected a Scene or a Problem, got {type(scene_or_problem).__name__}"
        )
    obj = problem.obj if obj is None else obj
    if not isinstance(grasps, GraspSet):
        raise InvalidConfig(f"grasps: expected a GraspSet, got {type(grasps).__name__}")
    p = check_pose(pose, "pose")
    world = grasps.transformed(pose_to_matrix(p))
    if len(world) == 0:
        return world
    ok = world.tcp[:, 2, 3] >= problem.table.height + cfg.min_tcp_height
    checker = _scene_checker(problem, obj, cfg)
    checker.set_object_pose(p)
    rows = np.flatnonzero(ok)
    opening = world.width[rows] / 2.0 + cfg.clearance
    ok[rows] = checker.approach_free(
        world.tcp[rows], opening, cfg.approach_opening, cfg.pregrasp_distance, cfg.approach_steps
    )
    return world.take(np.flatnonzero(ok))
