"""The one contact policy: which geom pairs of a scene count as a collision, in which state.

Every consumer (the planner's :class:`~mjx_reorient.motion.collision.CollisionChecker`, the plan
checker :func:`~mjx_reorient.motion.check.check_plan`, the physics monitor of
:func:`~mjx_reorient.motion.execution.execute_plan`, the grasp filter and the batched kernel's
reference checker) asks this module instead of writing its own rules.

Each colliding geom of a :class:`~mjx_reorient.world.scene.Scene` gets a *role*
(:data:`ROLES`): a robot link, the hand's palm, a finger pad, the target object, the table or
clutter (any other colliding scene geom counts as clutter: an obstacle). The rules, per pair of
roles and :class:`ContactState`:

=====================  ===============  ==================================================
pair                   rule name        counts
=====================  ===============  ==================================================
robot - robot          self-collision   always (pairs the model excludes or welds never)
robot - table          robot-table      always
robot - clutter        robot-clutter    always
link/palm - object     robot-object     always (outside the pads, even while holding)
pad - object           pad-object       only when not holding (``FREE``)
object - table         object-table     while holding; with ``HOLDING_ON_TABLE`` (lifting
                                        off, setting down) only deeper than
                                        ``table_tolerance``
object - clutter       object-clutter   while holding (a resting object is not moved by them)
=====================  ===============  ==================================================

The rule tables are plain arrays (:func:`role_table`), so a kernel can turn them into a pair mask
once on the host (:meth:`ContactPolicy.pair_mask`) and a MuJoCo model into contype/conaffinity bits
(:func:`contact_bits`). Distances (padding, exact penetration) are the consumer's business; the
policy only says which reported contacts count.
"""

from __future__ import annotations

import enum
import math
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np

from mjx_reorient.errors import InvalidConfig

__all__ = [
    "DEFAULT_TABLE_TOLERANCE",
    "ROLES",
    "RULES",
    "NONE",
    "LINK",
    "PALM",
    "PAD",
    "OBJECT",
    "TABLE",
    "CLUTTER",
    "ContactState",
    "Violation",
    "ContactPolicy",
    "role_table",
    "rule_of_roles",
    "contact_bits",
    "geom_bits",
]

DEFAULT_TABLE_TOLERANCE = 0.003
"""Largest penetration in [m] of the held object into the table tolerated while lifting off or
setting down (``HOLDING_ON_TABLE``)."""

NONE, LINK, PALM, PAD, OBJECT, TABLE, CLUTTER = range(7)
ROLES = ("none", "link", "palm", "pad", "object", "table", "clutter")
"""Role names by role id: ``none`` is a geom that never collides (visual) or is not in the scene."""

_ROBOT = (LINK, PALM, PAD)

RULES = (
    "self-collision",
    "robot-table",
    "robot-clutter",
    "robot-object",
    "pad-object",
    "object-table",
    "object-clutter",
)
"""Rule names by rule id (see the module docstring); -1 in :func:`rule_of_roles` means no rule."""

PALM_BODIES = ("hand",)
"""Robot bodies whose geoms are the palm (the rest of the gripper are the pads)."""
PAD_BODIES = ("left_finger", "right_finger")
"""Robot bodies whose geoms are the finger pads."""


class ContactState(enum.IntEnum):
    """What the gripper is doing, which decides the object's rules."""

    FREE = 0
    """The object rests on the table; the robot (pads included) must not touch it."""
    HOLDING = 1
    """The pads grasp the object; it moves with the hand and must touch neither table nor clutter."""
    HOLDING_ON_TABLE = 2
    """Holding while lifting off or setting down: object-table contact is tolerated up to
    ``table_tolerance``."""


def rule_of_roles() -> np.ndarray:
    """(R, R) int array: the rule id of each pair of roles (-1: never a collision). Symmetric."""
    n = len(ROLES)
    out = np.full((n, n), -1, dtype=np.int64)

    def put(a, b, rule):
        out[a, b] = out[b, a] = RULES.index(rule)

    for a in _ROBOT:
        for b in _ROBOT:
            put(a, b, "self-collision")
        put(a, TABLE, "robot-table")
        put(a, CLUTTER, "robot-clutter")
    put(LINK, OBJECT, "robot-object")
    put(PALM, OBJECT, "robot-object")
    put(PAD, OBJECT, "pad-object")
    put(OBJECT, TABLE, "object-table")
    put(OBJECT, CLUTTER, "object-clutter")
    return out


_RULE_OF_ROLES = rule_of_roles()
# Whether each rule can count in each state (rows: ContactState; columns: RULES).
_RULE_ACTIVE = np.array(
    [
        # self, r-table, r-clutter, r-object, pad-object, obj-table, obj-clutter
        [True, True, True, True, True, False, False],  # FREE
        [True, True, True, True, False, True, True],  # HOLDING
        [True, True, True, True, False, True, True],  # HOLDING_ON_TABLE (table: tolerance)
    ]
)


def role_table(state: ContactState) -> np.ndarray:
    """(R, R) bool: pairs of roles whose contacts may count in ``state`` (symmetric).

    In ``HOLDING_ON_TABLE`` object-table is True here; :meth:`ContactPolicy.counts` then applies
    the table tolerance to the contact's distance.
    """
    s = ContactState(state)
    rules = _RULE_OF_ROLES
    return (rules >= 0) & _RULE_ACTIVE[s][np.maximum(rules, 0)]


def contact_bits(table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """contype / conaffinity bits per role that make MuJoCo test exactly the pairs of ``table``.

    One bit per counted pair of roles ``(a, b)``, ``a <= b``: set in ``contype`` of ``a`` and
    ``conaffinity`` of ``b``. MuJoCo tests a pair iff ``ct1 & ca2 | ct2 & ca1`` is non-zero, which
    then holds exactly for the counted pairs, since each bit belongs to one ordered pair of roles.

    Args:
        table: (R, R) symmetric bool, e.g. :func:`role_table`.

    Returns:
        ``(contype, conaffinity)``, each (R,) int32.
    """
    table = np.asarray(table, dtype=bool)
    n = table.shape[0]
    ct = np.zeros(n, dtype=np.int64)
    ca = np.zeros(n, dtype=np.int64)
    bit = 0
    for a in range(n):
        for b in range(a, n):
            if table[a, b]:
                if bit >= 31:
                    raise InvalidConfig("contact_bits: more than 31 counted role pairs")
                ct[a] |= 1 << bit
                ca[b] |= 1 << bit
                bit += 1
    return ct.astype(np.int32), ca.astype(np.int32)


def geom_bits(roles, state: ContactState) -> tuple[np.ndarray, np.ndarray]:
    """contype / conaffinity per geom of a model whose geoms have ``roles`` (N,), for ``state``.

    For any MuJoCo model built from the scene's parts (the planner's checker with its held copy,
    a hand-and-obstacles model of the grasp filter): give each geom its role and write these bits,
    and MuJoCo's broadphase tests exactly the pairs the policy counts in ``state`` (model excludes
    and weld filtering aside). Geoms of role ``NONE`` get 0 / 0.

    Returns:
        ``(contype, conaffinity)``, each (N,) int32.
    """
    ct, ca = contact_bits(role_table(state))
    r = np.asarray(roles, dtype=np.int64)
    return ct[r].copy(), ca[r].copy()


@dataclass(frozen=True)
class Violation:
    """One contact that counts.

    Attributes:
        rule: its rule name (:data:`RULES`).
        geom1: geom id of the first geom (the robot or the object side, see :meth:`ContactPolicy.violations`).
        geom2: geom id of the second geom.
        dist: signed distance in [m]; negative is penetration.
    """

    rule: str
    geom1: int
    geom2: int
    dist: float


class ContactPolicy:
    """The contact rules resolved on one scene's geoms (host side, once per scene).

    Args:
        scene: a :class:`~mjx_reorient.world.scene.Scene`; its ``model`` gives the geom ids.
        table_tolerance: largest tolerated object-table penetration in [m] while lifting off or
            setting down (``HOLDING_ON_TABLE``).

    Attributes:
        roles: (ngeom,) role id of every geom of ``scene.model``.
        self_pairs: (ngeom, ngeom) bool: robot-robot pairs the scene model can report (different
            weld bodies, not ``<exclude>``-d, not parent and child).
        pads: geom ids of the finger pads, (left, right) lists.
    """

    def __init__(self, scene, table_tolerance: float = DEFAULT_TABLE_TOLERANCE):
        if not (math.isfinite(table_tolerance) and table_tolerance >= 0):
            raise InvalidConfig(
                f"table_tolerance: must be a finite number >= 0 m, got {table_tolerance!r}"
            )
        self.table_tolerance = float(table_tolerance)
        m = self.model = scene.model
        self.roles = self.roles_of_scene(scene)
        self.names = [m.geom(g).name for g in range(m.ngeom)]
        fingers = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in PAD_BODIES]
        self.pads = tuple(
            [g for g in range(m.ngeom) if self.roles[g] == PAD and m.geom_bodyid[g] == f]
            for f in fingers
        )
        self.self_pairs = _self_pairs(m, self.roles)
        self._masks = {s: self._pair_mask(s) for s in ContactState}

    @classmethod
    def of(cls, scene, table_tolerance: float = DEFAULT_TABLE_TOLERANCE) -> ContactPolicy:
        """The scene's policy, built on first use and shared by every consumer of that scene."""
        per_scene = _POLICIES.setdefault(scene, {})
        key = float(table_tolerance)
        if key not in per_scene:
            per_scene[key] = cls(scene, table_tolerance)
        return per_scene[key]

    @staticmethod
    def roles_of_scene(scene) -> np.ndarray:
        """(ngeom,) role ids of ``scene.model``'s geoms, from the ids the scene resolved."""
        m = scene.model
        roles = np.full(m.ngeom, NONE, dtype=np.int64)
        colliding = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        roles[colliding] = CLUTTER  # any other colliding scene geom is an obstacle
        roles[np.asarray(scene.clutter_geoms, dtype=int)] = CLUTTER
        roles[scene.table_geom] = TABLE
        roles[np.asarray(scene.object_geoms, dtype=int)] = OBJECT
        palm = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in PALM_BODIES]
        pad = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in PAD_BODIES]
        if min(palm + pad) < 0:
            raise InvalidConfig(f"the scene's robot lacks the bodies {PALM_BODIES + PAD_BODIES}")
        robot_geoms = np.asarray(scene.robot_geoms, dtype=int)
        body = m.geom_bodyid[robot_geoms]
        roles[robot_geoms] = np.where(
            np.isin(body, pad), PAD, np.where(np.isin(body, palm), PALM, LINK)
        )
        return roles

    def _pair_mask(self, state: ContactState) -> np.ndarray:
        r = self.roles
        mask = role_table(state)[r[:, None], r[None, :]]
        robot_pair = np.isin(r, _ROBOT)[:, None] & np.isin(r, _ROBOT)[None, :]
        mask &= ~robot_pair | self.self_pairs
        np.fill_diagonal(mask, False)
        return mask

    def pair_mask(self, state: ContactState) -> np.ndarray:
        """(ngeom, ngeom) bool, symmetric: geom pairs whose contacts may count in ``state``.

        Treat it as read-only (it is shared). ``HOLDING_ON_TABLE``'s object-table pairs are set;
        :meth:`counts` applies the tolerance to their distance.
        """
        return self._masks[ContactState(state)]

    def counts(self, geom1, geom2, state: ContactState, dist=None):
        """Whether contacts between ``geom1`` and ``geom2`` count in ``state``.

        Args:
            geom1, geom2: geom ids of ``scene.model`` (ints or arrays of the same shape).
            state: the gripper's state.
            dist: the contacts' signed distances in [m] (same shape); needed only for the table
                tolerance of ``HOLDING_ON_TABLE`` (without it such contacts count).

        Returns:
            bool, or a bool array of the shape of ``geom1``.
        """
        g1, g2 = np.asarray(geom1), np.asarray(geom2)
        out = self._masks[ContactState(state)][g1, g2]
        if state == ContactState.HOLDING_ON_TABLE and dist is not None:
            r1, r2 = self.roles[g1], self.roles[g2]
            table = ((r1 == OBJECT) & (r2 == TABLE)) | ((r1 == TABLE) & (r2 == OBJECT))
            out = out & ~(table & (np.asarray(dist) >= -self.table_tolerance))
        return out if out.ndim else bool(out)

    def rule(self, geom1: int, geom2: int) -> str:
        """The rule name of a pair of geoms ('' if the pair never counts)."""
        k = _RULE_OF_ROLES[self.roles[geom1], self.roles[geom2]]
        return RULES[k] if k >= 0 else ""

    def violations(
        self, data: mujoco.MjData, state: ContactState, max_dist: float = 0.0
    ) -> list[Violation]:
        """The counted contacts in ``data`` (after ``mj_collision`` on ``scene.model``).

        Args:
            data: data of ``scene.model`` (or of a model with the same geom ids).
            state: the gripper's state.
            max_dist: contacts count only when their signed distance is below this, in [m]
                (0: penetration only; a negative value tolerates that much penetration).

        Returns:
            One :class:`Violation` per counted contact, deepest first; ``geom1`` is the robot geom
            of robot pairs and the object of object-obstacle pairs.
        """
        n = int(data.ncon)
        if n == 0:
            return []
        g = np.asarray(data.contact.geom[:n])
        dist = np.asarray(data.contact.dist[:n])
        keep = np.flatnonzero(self.counts(g[:, 0], g[:, 1], state, dist) & (dist < max_dist))
        out = []
        for i in keep[np.argsort(dist[keep], kind="stable")]:
            a, b = int(g[i, 0]), int(g[i, 1])
            ra, rb = self.roles[a], self.roles[b]
            if (rb in _ROBOT and ra not in _ROBOT) or (ra in (TABLE, CLUTTER) and rb == OBJECT):
                a, b = b, a
            out.append(Violation(self.rule(a, b), a, b, float(dist[i])))
        return out

    def describe(self, v: Violation) -> str:
        """One readable line for a violation, e.g. ``carried object touches clutter: ...``."""
        what = {
            "self-collision": "self-collision",
            "robot-table": "robot touches an obstacle",
            "robot-clutter": "robot touches an obstacle",
            "robot-object": "robot touches the object outside the finger pads",
            "pad-object": "robot touches the object",
            "object-table": "carried object touches the table",
            "object-clutter": "carried object touches clutter",
        }[v.rule]
        return f"{what}: {self.geom_label(v.geom1)} and {self.geom_label(v.geom2)} ({max(0.0, -v.dist) * 1000:.2f} mm deep)"

    def geom_label(self, g: int) -> str:
        """'the table', "clutter 'clutter_1'", 'the object', or the geom's quoted name."""
        role = self.roles[g]
        if role == TABLE:
            return "the table"
        if role == CLUTTER:
            return f"clutter '{self.model.body(self.model.geom_bodyid[g]).name}'"
        if role == OBJECT:
            return "the object"
        return f"'{self.names[g]}'" if self.names[g] else f"geom {g}"


_POLICIES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _self_pairs(m: mujoco.MjModel, roles: np.ndarray) -> np.ndarray:
    """Robot-robot geom pairs the model can report: different welds, not excluded, not parent-child."""
    n = m.ngeom
    out = np.zeros((n, n), dtype=bool)
    rob = np.flatnonzero(np.isin(roles, _ROBOT))
    if len(rob) < 2:
        return out
    body = m.geom_bodyid[rob]
    weld = m.body_weldid[body]
    parent_weld = m.body_weldid[m.body_parentid[weld]]
    filter_parent = not (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    sig = set(int(s) for s in np.asarray(m.exclude_signature))
    for i in range(len(rob)):
        for j in range(i + 1, len(rob)):
            w1, w2 = int(weld[i]), int(weld[j])
            if w1 == w2:
                continue
            if (
                filter_parent
                and w1 != 0
                and w2 != 0
                and (w1 == parent_weld[j] or w2 == parent_weld[i])
            ):
                continue
            lo, hi = sorted((int(body[i]), int(body[j])))
            if (lo << 16) + hi in sig:
                continue
            out[rob[i], rob[j]] = out[rob[j], rob[i]] = True
    return out
