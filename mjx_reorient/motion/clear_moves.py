"""Straight moves that clear what the default ones do not (issue 17, session 7).

Two failures left problems of novel meshes unsolved although their grasps and IK were fine
(``experiments/issue17_s7_diag.py`` on 84 more dev2-split problems, seeds 50,050-50,133):

* **The held transit starts (or ends) inside the planner's padding.** The lift is
  ``lift_height`` (8 cm) straight up from the grasp, checked exactly; the transit from its top is
  planned with the 4 mm padding. An object resting beside a box taller than the lift (novel
  meshes 0.6-1.5 mm from a 10.3-10.7 cm box) is still beside it at the top, so every transit
  failed at once with ``start_in_collision`` ("transit while holding failed"). Here the lift (or,
  at the other end, the set-down) is extended straight up, in steps of ``lift_height / 2``, to
  the first height whose top is free with the padding; the longer straight piece is checked
  exactly like the default one, the transit keeps the padding.
* **The retreat after a release runs into clutter.** It backs the open hand out along the
  grasp's approach axis; for a side grasp beside clutter that is sideways into the clutter
  (``link6`` into a box). Here, when that straight move fails, the hand retreats straight up
  instead, then half back and half up (each ``retreat_distance`` long, checked exactly, with the
  released object an obstacle).

Both are tried only where the default piece fails, so every plan that existed before is
unchanged; no check is loosened.
"""

from __future__ import annotations

import numpy as np

from mjx_reorient.motion.ik import tcp_pose

__all__ = ["EXTRA_LIFTS", "clear_retreat", "clear_transit_ends"]

EXTRA_LIFTS = 4
"""Extensions tried, each ``lift_height / 2`` higher (8 cm -> up to 16 cm by default)."""


def _up(t: np.ndarray, dz: float) -> np.ndarray:
    out = t.copy()
    out[2, 3] += dz
    return out


def clear_retreat(seq, q_from: np.ndarray) -> np.ndarray | None:
    """A retreat from the release configuration ``q_from`` when the one along the approach axis
    failed: straight up, else back and up at 45 deg (``retreat_distance`` long), or None. The
    sequencer's checker must be in the released state (the object a free obstacle)."""
    d = seq.config.retreat_distance
    t = tcp_pose(seq.scene, q_from)
    back = -t[:3, 2]  # the approach axis reversed
    for direction in (np.array([0.0, 0.0, 1.0]), (back + [0.0, 0.0, 1.0])):
        if np.linalg.norm(direction) < 1e-6:
            continue
        to = t.copy()
        to[:3, 3] += d * direction / np.linalg.norm(direction)
        path = seq._straight(q_from, to)
        if path is not None:
            return path
    return None


def clear_transit_ends(seq, q_grasp, t_grasp, lift, t_place, down_rev):
    """``(lift, down_rev)`` with either piece extended straight up until its top is free with the
    padding (the sequencer's checker in the held state of the transit; the extension's straight
    moves are planned with table contact allowed, as the lift's). The pieces are returned
    unchanged where their top is free already or no extension clears it."""
    chk = seq.checker
    if chk.is_valid(lift[-1]) and chk.is_valid(down_rev[-1]):
        return lift, down_rev
    state = seq._state
    t_tcp_obj, width = chk.t_tcp_object, state[2]
    h = seq.config.lift_height
    for end in ("lift", "down"):
        piece = lift if end == "lift" else down_rev
        if chk.is_valid(piece[-1]):
            continue
        q0, t0 = (q_grasp, t_grasp) if end == "lift" else (down_rev[0], t_place)
        for k in range(1, EXTRA_LIFTS + 1):
            seq._held(t_tcp_obj, width, allow_table=True)
            longer = seq._straight(q0, _up(t0, h * (1.0 + 0.5 * k)))
            seq._held(t_tcp_obj, width, allow_table=False)
            if longer is None:
                break
            if chk.is_valid(longer[-1]):
                lift, down_rev = (longer, down_rev) if end == "lift" else (lift, longer)
                break
    return lift, down_rev
