"""Lifts and set-downs that keep the held object clear of the clutter (issue 17 item 5, s9).

The straight lift after a grasp and the straight set-down before a release are checked exactly
(no padding): the held object may pass a clutter item 0.1 mm away. In physics the position-
controlled arm does not run on the planned line: while it lifts at speed the hand lags a few
millimetres sideways (novel_dev2 n000_plate, start 1.81 mm from a box: the tcp ran 2.0 mm off
the planned line 25 mm up and the plate grazed the box, 0.2 mm of slip in the hand), and the
object slips about 1 mm in the grasp. A straight held piece is therefore accepted only if the
object keeps ``clearance`` from every clutter item wherever it has risen far enough to do so:

    distance(rise) >= min(clearance, distance at rest + slope * rise)

(the object's own resting distance at its first configuration, rise = the tcp's height above
it). An object that rests nearer than ``clearance`` to an item may so still leave it, but only
moving away from it. When the vertical piece breaks the rule, pieces tilted away from the
nearest item (horizontal run ``slope`` x rise, for the slopes in :data:`AWAY_SLOPES`) are tried;
where none passes, a pose the problem gives (start, goal) keeps its vertical piece (so no
problem loses its plan), a pose the planner chose (an intermediate placement) is refused.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mjx_reorient.motion.contacts import CLUTTER
from mjx_reorient.world import robot

__all__ = ["AWAY_SLOPES", "clear_lift", "given_pose", "held_clutter_profile", "lift_is_clear"]

AWAY_SLOPES = (0.5, 1.0)
"""Horizontal run per unit rise of the tilted pieces tried, away from the nearest item."""
RULE_SLOPE = 0.5
"""``slope`` of the rule: how fast the distance must grow with the rise towards ``clearance``."""
_TOL = 1e-5
BOX_SLACK = 0.005
"""[m] added to the bounding-box pre-test (IK waypoints and joint interpolation stray from the
straight line by well under this)."""


def held_clutter_profile(checker, qs: np.ndarray, clearance: float):
    """For each configuration of ``qs`` (N, 7) (the checker holding the object): the smallest
    signed distance [m] of the held object to the clutter, capped at ``clearance``, the tcp's
    height [m], and the horizontal unit vector pointing from the nearest item to the object at
    the first configuration (None when no item is nearer than ``clearance``).

    The held geoms' margins are widened to ``clearance`` (the robot's set to 0) for the one
    query and restored; other pairs are not looked at (the exact check judges them)."""
    m, d = checker.model, checker.data
    saved = m.geom_margin.copy()
    m.geom_margin[checker.robot_geoms] = 0.0
    m.geom_margin[checker.held_geoms] = clearance
    checker._sync_bodies()
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)
    is_clutter = np.asarray(checker.roles) == CLUTTER
    held = checker._is_held
    dist = np.full(len(qs), float(clearance))
    z = np.empty(len(qs))
    away = None
    try:
        for k, q in enumerate(qs):
            d.qpos[checker.arm_qpos] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            z[k] = d.site_xpos[site][2]
            best = None
            if d.ncon:
                g = d.contact.geom[: d.ncon]
                a = held[g[:, 0]] & is_clutter[g[:, 1]]  # normal: held -> clutter
                b = held[g[:, 1]] & is_clutter[g[:, 0]]
                hit = np.flatnonzero(a | b)
                if len(hit):
                    j = hit[np.argmin(d.contact.dist[hit])]
                    if d.contact.dist[j] < dist[k]:
                        dist[k] = float(d.contact.dist[j])
                        best = (-1.0 if a[j] else 1.0) * d.contact.frame[j, :3]
            if k == 0 and best is not None:
                h = np.array([best[0], best[1], 0.0])
                n = float(np.linalg.norm(h))
                away = h / n if n > 1e-6 else None
    finally:
        m.geom_margin[:] = saved
        checker._sync_bodies()
    return dist, z, away


def _world_boxes(m, d, geoms) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned world boxes (centre (G, 3), half extent (G, 3)) of ``geoms`` at ``d``'s
    kinematics, from the model's per-geom boxes (``geom_aabb``)."""
    c, h = m.geom_aabb[geoms, :3], m.geom_aabb[geoms, 3:]
    r = d.geom_xmat[geoms].reshape(-1, 3, 3)
    centre = d.geom_xpos[geoms] + np.einsum("gij,gj->gi", r, c)
    return centre, np.einsum("gij,gj->gi", np.abs(r), h)


def _far(checker, q_a: np.ndarray, q_b: np.ndarray, clearance: float) -> bool:
    """Whether no clutter geom's world box comes within ``clearance`` + :data:`BOX_SLACK` of the
    box around the held object's boxes at ``q_a`` and ``q_b`` (the ends of a straight move at
    constant orientation, whose sweep that box contains); then every distance exceeds
    ``clearance``."""
    m, d = checker.model, checker.data
    clutter = np.flatnonzero(np.asarray(checker.roles) == CLUTTER)
    if len(clutter) == 0:
        return True
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for q in (q_a, q_b):
        d.qpos[checker.arm_qpos] = q
        mujoco.mj_kinematics(m, d)
        c, h = _world_boxes(m, d, checker.held_geoms)
        lo, hi = np.minimum(lo, (c - h).min(axis=0)), np.maximum(hi, (c + h).max(axis=0))
    c, h = _world_boxes(m, d, clutter)
    gap = np.maximum(lo - (c + h), (c - h) - hi).max(axis=1)  # > 0: separated along an axis
    return bool(np.all(gap > clearance + BOX_SLACK))


def lift_is_clear(checker, path: np.ndarray, clearance: float) -> bool:
    """Whether the straight held piece ``path`` (N, 7), first configuration at rest, keeps the
    rule of the module docstring (densified as the exact check does). Answered from bounding
    boxes where no clutter item is near the whole piece."""
    path = np.asarray(path, dtype=float)
    if _far(checker, path[0], path[-1], clearance):
        return True
    qs = checker.densify(path)
    dist, z, _ = held_clutter_profile(checker, qs, clearance)
    need = np.minimum(clearance, dist[0] + RULE_SLOPE * np.maximum(z - z[0], 0.0))
    return bool(np.all(dist >= need - _TOL))


def clear_lift(seq, q0: np.ndarray, t0: np.ndarray, given_pose: bool) -> np.ndarray | None:
    """The straight held piece from the resting grasp ``q0`` / tcp ``t0`` (4, 4) up by the
    sequence's ``lift_height``: vertical, else tilted away from the nearest clutter item, that
    keeps ``seq.config.held_clearance``; the vertical one (or None) when none does and
    ``given_pose`` (the problem's start or goal), None otherwise. The sequencer's checker must
    be in the held state of the lift (table contact allowed)."""
    h = seq.config.lift_height
    c = seq.config.held_clearance
    up = t0.copy()
    up[2, 3] += h
    vertical = seq._straight(q0, up)
    if c <= 0.0:
        return vertical
    if vertical is not None and _clear(seq, vertical, c):
        return vertical
    _, _, away = held_clutter_profile(seq.checker, np.asarray(q0, float)[None], c)
    if away is not None:
        for s in AWAY_SLOPES:
            to = up.copy()
            to[:3, 3] += s * h * away
            path = seq._straight(q0, to)
            if path is not None and _clear(seq, path, c):
                return path
    return vertical if given_pose else None


def given_pose(problem, pose: np.ndarray) -> bool:
    """Whether ``pose`` (7,) is ``problem``'s start or goal (not a placement a planner chose)."""
    p = np.asarray(pose, dtype=float)
    return bool(
        np.allclose(p, problem.start_pose, atol=1e-9)
        or np.allclose(p, problem.goal_pose, atol=1e-9)
    )


def _clear(seq, path: np.ndarray, c: float) -> bool:
    """:func:`lift_is_clear`, memoised on the path and the checker's state."""
    key = (path.tobytes(), seq._state, c)
    cache = seq._clear_cache
    if key not in cache:
        cache[key] = lift_is_clear(seq.checker, path, c)
    return cache[key]
