"""The proof behind the ``no_chain`` verdict: no chain of resting poses, of any length, links
the start's grasps to the goal's.

The hand's table test of a grasp depends only on the object's tilt (its resting orientation),
not on its yaw or x-y, so ``T_b``, the grasps free against the table at orientation ``b`` (the
object far from the clutter), bounds the grasps usable at any pose of ``b``. A regrasp sequence
``start -> P_1 -> .. -> P_d -> goal`` needs a grasp shared by each consecutive pair, so with the
start's free grasps ``S`` and the goal's ``G`` the fewest intermediate poses any plan needs is
the shortest path ``S - T_1 - .. - T_d - G`` in the graph of orientations linked by shared
grasps. When every resting orientation of the object's hull is a node and there is no path, no
plan exists for this hand and grasp set (issue 17: on novel_dev this holds with 3x the grasps,
24 approaches per contact pair and approaches from below too, `experiments/issue17_unsolved.py`).
"""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["fewest_poses", "all_bases", "no_chain"]


def all_bases(obj, table_h: float, rots: np.ndarray, heights: np.ndarray, tol_deg: float = 2.0):
    """``rots`` (B, 3, 3) and ``heights`` (B,) with every resting orientation of the object's
    hull (:func:`~mjx_reorient.world.placements.resting_orientations`) not already among them
    (by downward normal within ``tol_deg``) appended."""
    from mjx_reorient.world.placements import resting_height, resting_orientations

    faces = resting_orientations(obj, table_h)
    normals = [-r[2] for r in rots]
    cos = np.cos(np.deg2rad(tol_deg))
    out_r, out_h = list(rots), list(heights)
    for r in faces.rotations:
        n = -r[2]
        if any(n @ m > cos for m in normals):
            continue
        normals.append(n)
        out_r.append(r)
        out_h.append(resting_height(obj, r, table_h))
    return np.asarray(out_r), np.asarray(out_h, float)


def fewest_poses(
    s_mask: np.ndarray, g_mask: np.ndarray, full: np.ndarray
) -> tuple[int | None, dict]:
    """Fewest intermediate poses linking ``s_mask`` (G,) to ``g_mask`` (G,) through the bases'
    table masks ``full`` (B, G): 0 when start and goal share a grasp, None when no chain of any
    length exists; and counts for the verdict's text (``s_bases``: bases sharing a grasp with
    the start, ``g_bases``: with the goal, ``linked``: bases reachable from the start)."""
    first = (full & s_mask).any(1)
    last = (full & g_mask).any(1)
    info = {"s_bases": int(first.sum()), "g_bases": int(last.sum()), "linked": 0}
    if (s_mask & g_mask).any():
        return 0, info
    fi = full.astype(np.float32)
    share = (fi @ fi.T) > 0
    dist = np.full(len(full), -1)
    q = deque(int(i) for i in np.flatnonzero(first))
    dist[first] = 1
    while q:
        i = q.popleft()
        for j in np.flatnonzero(share[i] & (dist < 0)):
            dist[j] = dist[i] + 1
            q.append(int(j))
    info["linked"] = int((dist > 0).sum())
    hit = dist[last & (dist > 0)]
    return (int(hit.min()) if hit.size else None), info


def no_chain(obj, table_h, masks_of, n_grasps, bases, s_mask, g_mask, max_depth):
    """``(code, text)`` of the ``no_chain`` (or ``chain_too_long``) verdict, proved over every
    resting orientation of the hull, or None when a chain of at most ``max_depth`` poses exists
    through orientations the candidate set left out.

    Args:
        obj, table_h: the object and the table top's z.
        masks_of: ``(rots, heights) -> (B, G)`` table masks of more bases.
        n_grasps: the object's grasps.
        bases: ``(rots, heights, full)`` the bases considered so far and their masks.
        s_mask, g_mask: (G,) free grasps at the start and the goal.
        max_depth: most intermediate poses of a chain the solver builds.
    """
    rots, heights, full = bases
    r_all, h_all = all_bases(obj, table_h, rots, heights)
    if len(r_all) > len(rots):
        full = np.concatenate([full, masks_of(r_all[len(rots) :], h_all[len(rots) :])])
    d, info = fewest_poses(s_mask, g_mask, full)
    n_s, n_g = int(s_mask.sum()), int(g_mask.sum())
    if d is None:
        return (
            "no_chain",
            "no chain of resting poses, of any length, shares grasps between start and goal: "
            f"the start's {n_s} free grasps are free at {info['s_bases']} of the object's "
            f"{len(r_all)} resting orientations ({info['linked']} linked to them by shared "
            f"grasps), the goal's {n_g} at {info['g_bases']}, none of them linked (any yaw and "
            f"position, {n_grasps} grasps): impossible for this hand",
        )
    if d > max_depth:
        return (
            "chain_too_long",
            "the shortest chain of resting poses sharing grasps between start and goal has "
            f"{d} intermediate poses, more than the {max_depth} the solver builds (long_depth)",
        )
    return None
