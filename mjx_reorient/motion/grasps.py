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

from mjx_reorient import diskcache
from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import check_pose, invert, pose_to_matrix
from mjx_reorient.motion import grasp_sampling as sampling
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

SAMPLERS = ("surface", "hull")
"""Names of the contact samplers of :class:`AntipodalGraspPlanner` (see :attr:`GraspConfig.sampler`)."""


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
    """Settings of the antipodal grasp planner and of the per-pose grasp filter."""

    sampler: str = "surface"
    """``"surface"``: contact pairs on the true surface, every approach about the contact line
    and every depth of :attr:`finger_depths`, no cap per object (:func:`grasp_sampling.
    surface_candidates`); ``"hull"``: the generator before issue 9 (convex pieces, one depth,
    object-frame NMS and :attr:`max_grasps` applied per object), kept as a baseline."""
    n_surface_samples: int = 1000
    """Surface points sampled (area-weighted) on the object."""
    n_rays: int = 3
    """Rays cast inwards per surface point: along the inward normal, then random directions
    inside the friction cone (these find the grasps across slanted faces, e.g. cones)."""
    balance_rays: bool = True
    """``"surface"`` sampler: after the first rays, cast one more from each contact along the
    bisector of its two normals (the best friction margin across non-parallel faces; adds grasps
    on triangular sections, cones and wedges)."""
    mu: float = 1.0
    """Friction coefficient; the friction cone's half angle is ``arctan(mu)``. The scene's objects
    have sliding friction 1.0 and the finger pads 1.2 (MuJoCo uses the larger); the quality
    threshold ``alpha`` keeps a margin inside this cone."""
    n_approach: int = 12
    """Approach directions per contact pair, evenly spaced about the contact line (the whole
    circle; at a pose those from below are dropped, so about half remain: top-down, tilted and
    side approaches)."""
    finger_depths: tuple[float, ...] = (0.005, 0.010, 0.020, 0.035)
    """How far the fingertips reach past the contact line in [m], one grasp per value; each in
    (0, pad length). Shallow ones (5 mm) let the fingers close on a 2 cm slab lying flat without
    touching the table. The ``"hull"`` sampler uses only the first (10 mm in :meth:`legacy`)."""
    shallow_penalty: float = 0.1
    """Fraction of quality lost by the shallowest depth relative to the deepest (linear)."""
    pair_nms_distance: float = 0.004
    """Contact pairs whose midpoints are closer than this [m] and whose lines are within
    :attr:`pair_nms_angle` of a better pair's are dropped before grasp frames are built."""
    pair_nms_angle: float = 0.2
    """Line angle [rad] of the contact-pair suppression above."""
    max_opening: float = robot.MAX_OPENING
    """Largest gap between the finger pads in [m] (the Panda hand: 0.08)."""
    clearance: float = 0.005
    """Extra opening per finger in [m] beyond half the contact width just before closing;
    widest grasp = ``max_opening - 2 * clearance`` (0.07 m, ``SequenceConfig.max_grasp_width``)."""
    approach_opening: float = robot.FINGER_MAX
    """Finger joint value in [m] on the approach (the executor moves with open fingers); at the
    grasp the fingers are checked from this down to half the width plus ``clearance``."""
    min_width: float = 0.004
    """Narrowest accepted object width at the contacts in [m]."""
    alpha: float = 0.5
    """The paper's quality threshold: only grasps with ``h > alpha`` are kept."""
    com_weight: float = 0.3
    """Largest fraction of quality lost for a contact line far from the centre of mass."""
    com_scale: float = 0.05
    """Distance in [m] of the contact line from the centre of mass at which that loss is full."""
    max_grasps: int = 8
    """Most grasps returned per object pose by :func:`grasp_filter.pose_grasps`, applied after
    every filter (hand collision, IK), best first (``"hull"``: per object, before posing)."""
    nms_distance: float = 0.01
    """A grasp within this tcp distance [m] and :attr:`nms_angle` of a better one is not
    returned (per object for ``"hull"``, among the survivors at a pose for ``"surface"``)."""
    nms_angle: float = 0.3
    """Rotation angle [rad] of the non-maximum suppression above."""
    hand_margin: float = 0.005
    """Collision margin in [m] between the hand and the table or clutter; above the IK
    checker's 4 mm robot padding, so a grasp kept here is not rejected again by the IK."""
    object_margin: float = 0.0005
    """Collision margin in [m] between the hand and the grasped object; the object may rise at
    most ``clearance - object_margin`` above a contact within a pad's footprint."""
    pregrasp_distance: float = 0.05
    """Length in [m] of the straight approach, back along the approach axis, that must be free."""
    approach_steps: int = 4
    """Hand poses checked on the approach, from the grasp to the pre-grasp inclusive."""
    min_tcp_height: float = 0.005
    """Posed grasps whose tcp is lower than this above the table top [m] are dropped."""
    max_approach_up: float = 0.1
    """Largest upward component of a posed grasp's approach direction (unit vector; 0 is
    horizontal): grasps come from the upper hemisphere."""
    seed: int = 0
    """Seed of the surface sampling."""

    @staticmethod
    def legacy(**overrides) -> GraspConfig:
        """The generator before issue 9: ``"hull"`` sampler, 8 approaches, one 10 mm depth,
        200 grasps per object chosen by quality before any per-pose filter."""
        base = dict(
            sampler="hull", n_approach=8, finger_depths=(0.010,), max_grasps=200, balance_rays=False
        )
        base.update(overrides)
        return GraspConfig(**base)

    def __post_init__(self):
        if self.sampler not in SAMPLERS:
            raise InvalidConfig(
                f"GraspConfig.sampler: {self.sampler!r} is unknown; valid: {list(SAMPLERS)}"
            )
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
        pos = ("mu", "max_opening", "com_scale", "nms_angle", "pair_nms_angle")
        for name in pos:
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0:
                raise InvalidConfig(f"GraspConfig.{name} must be a positive number, got {v}")
        nonneg = (
            "clearance",
            "min_width",
            "nms_distance",
            "pair_nms_distance",
            "hand_margin",
            "object_margin",
            "pregrasp_distance",
            "min_tcp_height",
        )
        for name in nonneg:
            v = float(getattr(self, name))
            if not np.isfinite(v) or v < 0:
                raise InvalidConfig(f"GraspConfig.{name} must be a number >= 0, got {v}")
        depths = np.asarray(self.finger_depths, dtype=float).reshape(-1)
        pad = hand_geometry().pad_length
        if depths.size == 0 or not np.all((depths > 0) & (depths < pad)):
            raise InvalidConfig(
                f"GraspConfig.finger_depths must be numbers in (0, {pad:.3f}) m, "
                f"got {self.finger_depths!r}"
            )
        if not 0.0 <= self.alpha < 1.0:
            raise InvalidConfig(f"GraspConfig.alpha must be in [0, 1), got {self.alpha}")
        if not 0.0 <= self.com_weight < 1.0:
            raise InvalidConfig(f"GraspConfig.com_weight must be in [0, 1), got {self.com_weight}")
        if not 0.0 <= self.shallow_penalty < 1.0:
            raise InvalidConfig(
                f"GraspConfig.shallow_penalty must be in [0, 1), got {self.shallow_penalty}"
            )
        if not -1.0 <= self.max_approach_up <= 1.0:
            raise InvalidConfig(
                f"GraspConfig.max_approach_up must be in [-1, 1], got {self.max_approach_up}"
            )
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
        clutter_only: check the hand against the clutter alone (the table and the object are
            left out, for callers that have already tested them).
    """

    def __init__(
        self,
        obj: objlib.ObjectModel,
        problem=None,
        margin: float = 0.002,
        object_margin: float = 0.0005,
        clutter_only: bool = False,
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
            elif clutter_only and (g.parent.name == "grasp_object" or g.name == "table"):
                g.contype, g.conaffinity = 0, 0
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


def _fingerprint(obj: objlib.ObjectModel) -> str:
    h = hashlib.sha1(str(obj.name).encode())
    for hull in obj.hulls:
        h.update(np.ascontiguousarray(hull.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(obj.mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(obj.mesh.faces, dtype=np.int64).tobytes())
    h.update(np.asarray(obj.com, dtype=np.float64).tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------------------------------------
# Planners


class GraspPlanner(abc.ABC):
    """Interface of a grasp planner: grasps of an object in its own frame, best first."""

    @abc.abstractmethod
    def object_grasps(self, obj: objlib.ObjectModel) -> GraspSet:
        """Grasps of ``obj`` in the object frame, sorted by quality (descending)."""


_GRASP_CACHE_FORMAT = "mjx_reorient.grasps/1"
"""Bumped whenever the grasp search changes, so stale on-disk entries are not reused."""
_GRASP_FIELDS = ("tcp", "width", "quality", "contacts", "index")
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
        result = self._cached_compute(obj)
        for arr in (result.tcp, result.width, result.quality, result.contacts, result.index):
            arr.flags.writeable = False
        _OBJECT_CACHE[key] = result
        while len(_OBJECT_CACHE) > _OBJECT_CACHE_SIZE:
            _OBJECT_CACHE.popitem(last=False)
        return result

    def _cached_compute(self, obj: objlib.ObjectModel) -> GraspSet:
        """:meth:`_compute`, through the on-disk cache (:mod:`mjx_reorient.diskcache`): the grasps
        of an object take seconds to find and depend only on the object and the config, so a
        new process (a ``solve``) reads them instead of searching again."""
        h = hashlib.sha256(_GRASP_CACHE_FORMAT.encode())
        h.update(_fingerprint(obj).encode())
        h.update(repr(self.config).encode())
        h.update(repr(hand_geometry()).encode())
        path = diskcache.cache_dir() / "grasps" / f"{h.hexdigest()}.npz"
        z = diskcache.read_npz(path, _GRASP_FIELDS)
        if z is not None and len({len(v) for v in z.values()}) == 1:
            return GraspSet(**z)
        result = self._compute(obj)
        diskcache.write_npz(path, **{k: getattr(result, k) for k in _GRASP_FIELDS})
        return result

    def _compute(self, obj: objlib.ObjectModel) -> GraspSet:
        cfg = self.config
        tip = hand_geometry().tip_reach
        if cfg.sampler == "surface":
            tcp, width, quality, contacts = sampling.surface_candidates(obj, cfg, tip)
        else:
            tcp, width, quality, contacts = sampling.hull_candidates(obj, cfg, tip)
        if len(tcp) == 0:
            return GraspSet.empty()
        checker = _object_checker(obj, cfg)
        checker.set_object_pose([0, 0, 0, 1, 0, 0, 0])
        opening = width / 2.0 + cfg.clearance
        if cfg.sampler == "surface":
            # No cap and no suppression here: which grasps are usable depends on the pose, so
            # the cap comes after the per-pose filters (grasp_filter.pose_grasps).
            free = checker.approach_free(
                tcp, opening, cfg.approach_opening, cfg.pregrasp_distance, cfg.approach_steps
            )
            idx = np.flatnonzero(free)
            return GraspSet(
                tcp=tcp[idx],
                width=width[idx],
                quality=quality[idx],
                contacts=contacts[idx],
                index=np.arange(len(idx)),
            )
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
