"""Cheap MuJoCo checks of a segment's straight pieces at the scene PCE's own IK configurations.

The scene PCE's features (:mod:`~mjx_reorient.batch.segment_features`) see the straight pieces
through box clearances and an IK walk without collisions; most failed segments fail there, by a
collision of the arm or the held object along the piece. These columns add the collision test
itself, at a few configurations the features' IK already gives (session 8 of issue 15):

* the start and goal configurations (``ik_configurations``; a carry's placement solved from the
  lift's top, as the label pipeline and the sequencer seed it, not from the grasp), tested in
  the state the sequencer tests them in (with the sequencer's padding);
* each straight piece (the retreat or the lift at the start; the approach or the set-down at
  the goal; the final retreat) walked in :data:`STEPS` waypoints of damped-least-squares IK from
  its end configuration, and the waypoints tested without padding (as ``check_path`` does):
  the share of waypoints in collision and whether the walk converged.

States: an empty hand with the object resting where it is grasped or released; a carry holds
the object at its grasp (table contact tolerated) for the lift, the placement and the set-down;
the final retreat has the object resting at the goal. One ``CollisionChecker`` per scene is put
into each state in turn (rows grouped by state). Cost: measured per segment beside the real check
in BENCHMARKS.md, "Issue 15 item 2, session 8".
"""

from __future__ import annotations

import numpy as np

from mjx_reorient.batch import segment_features as sf
from mjx_reorient.geometry import matrix_to_pose
from mjx_reorient.world import robot

__all__ = ["CHECK_NAMES", "STEPS", "check_features", "scene_checker"]

STEPS = 4
"""IK waypoints along an 8 cm piece (2 cm apart; the end configuration is waypoint 0)."""

CHECK_NAMES = [
    "start_valid",
    "first_walk_ok",
    "first_hits",
    "goal_valid",
    "place_ok",
    "last_walk_ok",
    "last_hits",
    "final_walk_ok",
    "final_hits",
    "place_joint_dist",
    "place_limit_margin",
]
"""Columns of :func:`check_features` (1 = valid / converged; hits = share in collision)."""

_LEN = 0.08


def scene_checker(problem):
    """The one ``CollisionChecker`` of a problem's scene that :func:`check_features` uses."""
    from mjx_reorient.motion.collision import CollisionChecker
    from mjx_reorient.world.scene import Scene

    return CollisionChecker(Scene(problem))


def _dls(targets, seeds):
    """Damped-least-squares IK of tcp ``targets`` (M, 4, 4) from ``seeds`` (M, 7), no restarts:
    (q (M, 7), converged (M,))."""
    from mjx_reorient.motion.ik import IKConfig
    from mjx_reorient.motion.ik_rows import solve_dls_rows

    return solve_dls_rows(sf._model(), targets, seeds, IKConfig(solver="dls", n_seeds=0))


def _walk(q0, t_from, to, steps):
    """IK along lines from ``q0`` (M, 7): (configurations (M, steps + 1, 7), converged (M,)).

    A waypoint that does not converge (or jumps) fails the line, and the walk goes on from
    where its run ended, as ``ik_jax.straight`` does: the far end's configuration is tested even
    when the line fails (most failed approaches and retreats of the labels collide there)."""
    m = len(q0)
    out = np.empty((m, steps + 1, 7))
    out[:, 0] = q0
    good = np.ones(m, bool)
    q = q0.copy()
    for k in range(1, steps + 1):
        tgt = t_from.copy()
        tgt[:, :3, 3] += (to - t_from[:, :3, 3]) * (k / steps)
        qs, ok = _dls(tgt, q)
        jump = np.linalg.norm(qs - q, axis=1) > 0.25
        good &= ok & ~jump
        q = qs  # as the label pipeline's walk (ik_jax.straight): on from where the run ended
        out[:, k] = q
    return out, good


def _test(ck, states: list, qs: np.ndarray, exact: bool) -> np.ndarray:
    """Validity of configurations ``qs`` (M, K, 7), row i tested in ``states[i]``:
    ``("free", pose (7,))`` or ``("held", t_tcp_obj (4, 4), width)``. Returns (M, K) bool."""
    m, k = qs.shape[:2]
    out = np.ones((m, k), bool)
    groups: dict = {}
    for i, s in enumerate(states):
        if s is None:
            continue
        key = (s[0], np.round(np.asarray(s[1]), 9).tobytes(), s[2] if len(s) > 2 else 0.0)
        groups.setdefault(key, (s, []))[1].append(i)
    for s, rows in groups.values():
        rows = np.asarray(rows)
        if s[0] == "free":
            ck.set_object_pose(s[1])
        else:
            ck.set_attached(s[1], finger_opening=float(s[2]), allow_table_contact=True)
        out[rows] = ck.is_valid_batch(qs[rows].reshape(-1, 7), exact=exact).reshape(len(rows), k)
        if s[0] != "free":
            ck.release(finger_opening=robot.MAX_OPENING)
    return out


def check_features(ck, seg: sf.Segments, q_start=None, q_goal=None, return_q: bool = False):
    """(N, len(CHECK_NAMES)) float32 columns of ``seg`` with ``ck`` the scene's checker
    (:func:`scene_checker`; its free object is moved, it is left empty-handed).

    ``q_start``, ``q_goal`` (N, 7): end configurations to use instead of the features' IK where
    finite (a diagnosis with the label pipeline's own configurations; not at solve time).
    ``return_q``: also return the end configurations used, ``(columns, q_s, q_g)``."""
    n = len(seg)
    ts, tg = np.asarray(seg.start_tcp, float), np.asarray(seg.goal_tcp, float)
    carry = np.asarray(seg.carrying, bool)
    retreat = np.asarray(seg.retreat_first, bool) & ~carry
    final = np.asarray(seg.final_retreat, bool) & carry
    home = ~carry & ~retreat
    width = np.asarray(seg.width, float)
    obj_a = np.asarray(seg.obj_start, float)
    hold = np.einsum("nij,njk->nik", sf._inv(ts), obj_a)
    obj_b = np.einsum("nij,njk->nik", tg, hold)
    pose_a, pose_b = matrix_to_pose(obj_a), matrix_to_pose(obj_b)
    q_s, _ = sf.ik_configurations(ts)
    if q_start is not None:
        q_s = np.where(np.isfinite(q_start).all(1)[:, None], q_start, q_s)
    out = np.zeros((n, len(CHECK_NAMES)))
    out[:, [0, 1, 3, 4, 5, 7]] = 1.0
    # first piece: the retreat (object resting where released) or the lift (held)
    fr = np.flatnonzero(~home)
    to = ts[fr, :3, 3] + np.where(
        carry[fr, None], np.array([0.0, 0.0, _LEN]), -_LEN * ts[fr, :3, 2]
    )
    w_first, ok_first = _walk(q_s[fr], ts[fr], to, STEPS)
    out[fr, 1] = ok_first
    # goal configuration: a free segment's grasp from home; a carry's placement from the top
    q_g = np.tile(robot.HOME_Q, (n, 1))
    seed = np.tile(robot.HOME_Q, (n, 1))
    top = np.full(n, -1)
    top[fr] = np.arange(len(fr))
    cr = np.flatnonzero(carry)
    seed[cr] = w_first[top[cr], -1]
    free_rows = np.flatnonzero(~carry)
    q_g[free_rows], _ = sf.ik_configurations(tg[free_rows])
    if len(cr):
        qp, okp = _dls(tg[cr], seed[cr])
        q_g[cr] = np.where(okp[:, None], qp, seed[cr])
        out[cr, 4] = okp
        out[cr, 9] = np.linalg.norm(q_g[cr] - q_s[cr], axis=1)
    if q_goal is not None:
        q_g = np.where(np.isfinite(q_goal).all(1)[:, None], q_goal, q_g)
    span = robot.JOINT_UPPER - robot.JOINT_LOWER
    out[:, 10] = (np.minimum(q_g - robot.JOINT_LOWER, robot.JOINT_UPPER - q_g) / span).min(1)
    # last piece: the approach backwards from the grasp, or the set-down (from the place, up)
    to = tg[:, :3, 3] + np.where(carry[:, None], np.array([0.0, 0.0, _LEN]), -_LEN * tg[:, :3, 2])
    w_last, ok_last = _walk(q_g, tg, to, STEPS)
    out[:, 5] = ok_last
    fi = np.flatnonzero(final)
    w_fin = np.zeros((0, STEPS + 1, 7))
    if len(fi):
        w_fin, ok_fin = _walk(q_g[fi], tg[fi], tg[fi, :3, 3] - _LEN * tg[fi, :3, 2], STEPS)
        out[fi, 7] = ok_fin

    # the tests, each in its state
    def held(i):
        return ("held", hold[i], width[i])

    # an empty hand's object rests where it is grasped (pose_a); a carry's rests at its pick
    st_start = [None if home[i] else ("free", pose_a[i]) for i in range(n)]
    out[:, 0] = _test(ck, st_start, q_s[:, None], exact=False)[:, 0]
    st_first = [("free", pose_a[i]) if retreat[i] else held(i) for i in fr]
    out[fr, 2] = 1.0 - _test(ck, st_first, w_first[:, 1:], exact=True).mean(1)
    st_goal = [held(i) if carry[i] else ("free", pose_a[i]) for i in range(n)]
    out[:, 3] = _test(ck, st_goal, q_g[:, None], exact=False)[:, 0]
    out[:, 6] = 1.0 - _test(ck, st_goal, w_last[:, 1:], exact=True).mean(1)
    if len(fi):
        st_fin = [("free", pose_b[i]) for i in fi]
        out[fi, 8] = 1.0 - _test(ck, st_fin, w_fin[:, 1:], exact=True).mean(1)
    ck.release(finger_opening=robot.MAX_OPENING)
    if return_q:
        return out.astype(np.float32), q_s, q_g
    return out.astype(np.float32)
