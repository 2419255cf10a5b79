"""Ground truth and agreement for the planning kernel: kept for tests and benchmarks.

* :class:`ReferenceChecker`: MuJoCo C's ``mj_kinematics`` + ``mj_collision`` of the same query as
  :func:`~mjx_reorient.batch.collision_mjx.check_config` (only the contacts the kernel models);
* :func:`mjx_contact_check`: MJX's own contact pipeline, measured against the kernel, never used
  to plan (its capsule-box test misses contacts, LEADS.md);
* :class:`Agreement` / :func:`agreement`: miss and false-alarm rates against MuJoCo C, and the
  test distributions (:func:`sample_configs`, :func:`boundary_configs`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from mjx_reorient.batch.kernel_geometry import FAR
from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import check_pose
from mjx_reorient.world import robot

__all__ = [
    "ContactModel",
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

HAND_BODIES = ("hand", "left_finger", "right_finger")
"""Bodies that hold a carried object: never tested against it (as in the kernel)."""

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
