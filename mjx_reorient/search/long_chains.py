"""Chains through the graph of shared grasps, of any length (issue 17, session 7).

:func:`paths` enumerates the base paths ``b_1 .. b_d`` of exactly ``d`` distinct resting
orientations whose consecutive pairs share a grasp (the first with the start's grasps, the last
with the goal's), the ones with the widest narrowest edge first. :func:`longer` serves the case
the candidate set used to give up on with ``chain_too_long``: no chain of at most ``max_depth``
poses exists, but the proof over every resting orientation of the hull
(:mod:`~mjx_reorient.search.chain_proof`) finds a longer one. Then the bases are extended to every
resting orientation and the chains of the shortest length, at most ``long_depth``, are returned
for the candidate set to place and the solver to plan (novel_dev2 n023_lumpy: 4 poses).
"""

from __future__ import annotations

import numpy as np

from mjx_reorient.search import chain_proof

__all__ = ["paths", "longer"]


def paths(
    ns, ng, share, depth: int, limit: int, cap: int | None = -1
) -> list[tuple[tuple[int, ...], int]]:
    """Base paths of exactly ``depth`` distinct bases, each consecutive pair sharing a grasp
    (``share[a, b] > 0``), the first sharing with the start (``ns > 0``), the last with the
    goal (``ng > 0``): ``[(path, narrowest count)]``, widest first, at most ``limit``.

    Args:
        ns, ng: (B,) grasps each base shares with the start / the goal.
        share: (B, B) grasps shared by two bases (diagonal ignored).
        depth: bases per path (>= 1).
        limit: most paths returned.
        cap: most paths collected before the ranking; -1: ``max(4 * limit, 64)`` (long chains,
            where enumerating all can explode), None: all (the short chains of the candidates).
    """
    ns, ng, share = np.asarray(ns), np.asarray(ng), np.asarray(share)
    n = len(ns)
    link = share > 0
    np.fill_diagonal(link, False)
    # hops[b]: fewest bases from b to one sharing with the goal (1 = b itself), by BFS.
    hops = np.full(n, n + 1)
    hops[ng > 0] = 1
    frontier = ng > 0
    h = 1
    while frontier.any():
        nxt = link[:, frontier].any(1) & (hops > n)
        h += 1
        hops[nxt] = h
        frontier = nxt
    found: list[tuple[tuple[int, ...], int]] = []
    if cap == -1:
        cap = max(4 * limit, 64)  # paths collected before ranking (widest first)

    def grow(path: list[int], width: int) -> None:
        if cap is not None and len(found) >= cap:
            return
        left = depth - len(path)
        b = path[-1]
        if left == 0:
            if ng[b] > 0:
                found.append((tuple(path), int(min(width, ng[b]))))
            return
        for c in np.flatnonzero(link[b]):
            if int(c) not in path and hops[c] <= left:
                grow([*path, int(c)], min(width, int(share[b, c])))

    for a in np.flatnonzero(ns > 0):
        if hops[a] <= depth:
            grow([int(a)], int(ns[a]))
    found.sort(key=lambda pw: -pw[1])
    return found[:limit]


def longer(obj, table_h, masks_of, bases, s_mask, g_mask, max_depth, long_depth, limit):
    """The shortest chains of at most ``max(long_depth, max_depth)`` poses through every resting
    orientation of the hull, for when the candidate set's own bases gave none of at most
    ``max_depth`` (the chain is longer, or runs through orientations the set left out):
    ``(rots, heights, full, paths)`` with the bases extended (``paths`` empty when there is
    none: the caller's verdict then proves why).

    Args:
        obj, table_h: the object and the table top's z.
        masks_of: ``(rots, heights) -> (B, G)`` table masks of more bases.
        bases: ``(rots, heights, full)`` the bases considered so far and their masks.
        s_mask, g_mask: (G,) free grasps at the start and the goal.
        max_depth, long_depth: most intermediate poses of a chain built here (the larger).
        limit: most chains returned.
    """
    rots, heights, full = bases
    long_depth = max(long_depth, max_depth)
    r_all, h_all = chain_proof.all_bases(obj, table_h, rots, heights)
    if len(r_all) > len(rots):
        full = np.concatenate([full, masks_of(r_all[len(rots) :], h_all[len(rots) :])])
    d, _ = chain_proof.fewest_poses(s_mask, g_mask, full)
    if d is None or d > long_depth or d < 1:
        return r_all, h_all, full, []
    fi = full.astype(np.float32)
    share = (fi @ fi.T).astype(int)
    ns, ng = (full & s_mask).sum(1), (full & g_mask).sum(1)
    for depth in range(d, long_depth + 1):
        out = paths(ns, ng, share, depth, limit)
        if out:
            return r_all, h_all, full, out
    return r_all, h_all, full, []
