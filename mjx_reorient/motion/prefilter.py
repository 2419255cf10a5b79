"""Batched hand masks: which grasps the hand can approach and close at many object poses at once.

:func:`hand_masks` is the hand filter of :meth:`~mjx_reorient.motion.grasp_filter.PoseFilter.free`
(steps 1-3 of :mod:`~mjx_reorient.motion.grasp_filter`) for several poses in one vectorized pass:

1. approaches from the upper hemisphere with the tcp high enough above the table (numpy);
2. every hand box (palm, both finger pads) clear of the table top by ``hand_margin`` with the
   fingers closing and open at the grasp and open at the pre-grasp. A box's lowest point is its
   centre's height less its half extent along z, ``sum_j |A_zj| h_j`` for world axes ``A`` and half
   sizes ``h``: the lowest of its 8 corners without forming them;
3. the swept boxes' bounding boxes (the same extents about the three states' centres) against the
   clutter items' boxes; the grasps where one meets go to the hand's MuJoCo checker
   (:meth:`~mjx_reorient.motion.hand.HandChecker.approach_free`), all poses' in one call (that
   checker holds the clutter only, so the object's pose does not enter).

The rows of all poses are stacked, so the per-call costs (the tcp transforms, the extents, the
clutter test, the checker loop) are paid once for all of them.
"""

from __future__ import annotations

import numpy as np

from mjx_reorient import deadline
from mjx_reorient.geometry import check_pose, pose_to_matrix
from mjx_reorient.motion.hand import hand_boxes
from mjx_reorient.world import robot

__all__ = ["hand_masks", "pose_factor", "side_factor"]


SIDE_PENALTY = 0.1
"""Fraction of quality lost by a horizontal approach relative to a top-down one (linear in
``1 + approach_z``): among equally good contacts, grasps from above come first."""

BACK_PENALTY = 0.3
"""Fraction of quality lost by a horizontal approach pointing straight at the robot's base."""

ROW_CHUNK = 16384
"""Grasp rows whose hand boxes are bounded in one vectorised block (a deadline is checked
between blocks; the rows are independent, so the masks do not depend on it)."""


def side_factor(approach_z: np.ndarray) -> np.ndarray:
    """Quality factor of an approach direction's z component: 1 top-down, 0.9 horizontal."""
    return 1.0 - SIDE_PENALTY * np.clip(1.0 + np.asarray(approach_z), 0.0, 1.0)


def pose_factor(tcp: np.ndarray) -> np.ndarray:
    """Per-pose quality factor of world grasps (N, 4, 4): :func:`side_factor` times a penalty
    for approaches that point back towards the robot's base (the hand reaching over the object
    and pulling towards the base; from there the straight retreat soon leaves the workspace)."""
    a = tcp[:, :3, 2]
    radial = tcp[:, :2, 3] / np.maximum(np.linalg.norm(tcp[:, :2, 3], axis=1, keepdims=True), 1e-9)
    back = np.clip(-np.einsum("ij,ij->i", a[:, :2], radial), 0.0, 1.0)
    return side_factor(a[:, 2]) * (1.0 - BACK_PENALTY * back)


def _box_bounds(tcp: np.ndarray, states) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest world coordinates of each hand box over the hand states.

    Args:
        tcp: world tcp transforms, (R, 4, 4).
        states: ``(opening (R,), back)`` pairs: finger joint value [m] and the distance [m] the
            hand is moved back along its approach (z) axis.

    Returns:
        ``lo``, ``hi``: (R, 3, B) bounds [m] (axis first, as the corners of ``hand_corners``).
    """
    hb = hand_boxes()
    r = len(tcp)
    rot = np.ascontiguousarray(tcp[:, :3, :3])
    flat = rot.reshape(-1, 3)  # rows of every rotation: one (3R, 3) @ (3, n) product each
    # half extent of each box along each world axis: sum_k |(R R_b)_ik| h_bk
    ext = np.stack(
        [(np.abs(flat @ hb.rot[b]) @ hb.half[b]).reshape(r, 3) for b in range(len(hb.half))],
        axis=2,
    )  # (R, 3, B)
    rc = (flat @ hb.centre.T).reshape(r, 3, -1)  # (R, 3, B)
    rs = (flat @ hb.slide.T).reshape(r, 3, -1)
    rz = rot[:, :, 2, None]
    pos = tcp[:, :3, 3, None]
    lo = hi = None
    for opening, back in states:
        c = rc + np.asarray(opening)[:, None, None] * rs - back * rz + pos
        lo = c if lo is None else np.minimum(lo, c)
        hi = c if hi is None else np.maximum(hi, c)
    return lo - ext, hi + ext


def _clear_rows(t, width, cfg, top: float, clutter) -> tuple[np.ndarray, np.ndarray]:
    """Steps 1-3 before the MuJoCo check on world grasps ``t`` (R, 4, 4) of ``width`` (R,):
    (R,) whether the hand clears the table top by ``cfg.hand_margin``, and the rows among those
    whose swept boxes meet a ``clutter`` box (K, 2, 3) (the MuJoCo checker decides them)."""
    close = np.minimum(width / 2.0 + cfg.clearance, robot.FINGER_MAX)
    wide = np.maximum(close, cfg.approach_opening)
    lo, hi = _box_bounds(t, [(close, 0.0), (wide, 0.0), (wide, cfg.pregrasp_distance)])
    clear = lo[:, 2].min(axis=1) >= top + cfg.hand_margin
    keep = np.flatnonzero(clear)
    if not (keep.size and len(clutter)):
        return clear, np.zeros(0, dtype=int)
    lo, hi = lo[keep], hi[keep]
    meets = np.all(
        (lo[:, None] <= clutter[None, :, 1, :, None])
        & (hi[:, None] >= clutter[None, :, 0, :, None]),
        axis=2,
    ).any(axis=(1, 2))
    return clear, keep[meets]


def hand_masks(pose_filter, poses, only=None) -> list[tuple[np.ndarray, np.ndarray]]:
    """The hand filter of ``pose_filter`` (a :class:`~mjx_reorient.motion.grasp_filter.PoseFilter`)
    at every pose of ``poses`` (P of (7,)), in one pass; see the module docstring.

    Args:
        pose_filter: holds the object's grasps, the grasp settings and the hand checker.
        poses: object poses (7,) each.
        only: grasp rows; only those are tested (the others are reported not free).

    Returns:
        Per pose, ``mask`` (G,) bool over the object's grasps and the per-pose quality (G,)
        (the grasp's quality times :func:`pose_factor`).
    """
    pf = pose_filter
    cfg = pf.config
    grasps = pf.grasps
    g = len(grasps)
    ps = [check_pose(p, "pose") for p in poses]
    out = [(np.zeros(g, dtype=bool), np.zeros(g if g else 0)) for _ in ps]
    if g == 0 or not ps:
        return [(m, np.zeros(0)) for m, _ in out] if g == 0 else out
    top = float(pf.problem.table.height)
    sub = None
    if only is not None:
        sub = np.zeros(g, dtype=bool)
        sub[np.asarray(only, dtype=int)] = True
    tcps, rows, which = [], [], []
    for i, p in enumerate(ps):
        deadline.check()
        tcp = pose_to_matrix(p) @ grasps.tcp
        out[i] = (out[i][0], np.asarray(grasps.quality) * pose_factor(tcp))
        ok = (tcp[:, 2, 2] <= cfg.max_approach_up) & (tcp[:, 2, 3] >= top + cfg.min_tcp_height)
        if sub is not None:
            ok &= sub
        r = np.flatnonzero(ok)
        tcps.append(tcp[r])
        rows.append(r)
        which.append(np.full(r.size, i))
    t = np.concatenate(tcps)
    rows, which = np.concatenate(rows), np.concatenate(which)
    if rows.size:
        width = np.asarray(grasps.width)[rows]
        clear = np.zeros(rows.size, dtype=bool)
        near = []
        for c0 in range(0, rows.size, ROW_CHUNK):
            deadline.check()  # a block of rows is the unit of work (a bounded caller's deadline)
            sl = slice(c0, c0 + ROW_CHUNK)
            clear[sl], c_near = _clear_rows(t[sl], width[sl], cfg, top, pf._clutter)
            near.append(c_near + c0)
        near = np.concatenate(near)
        if near.size:
            deadline.check()
            hc = pf.hand_checker
            ok_near = hc.approach_free(
                t[near],
                width[near] / 2.0 + cfg.clearance,
                cfg.approach_opening,
                cfg.pregrasp_distance,
                cfg.approach_steps,
            )
            clear[near[~ok_near]] = False
        for i in range(len(ps)):
            out[i][0][rows[clear & (which == i)]] = True
    return out
