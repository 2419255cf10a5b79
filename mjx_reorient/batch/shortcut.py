"""Shortcutting of the batched planner's paths: random shortcuts, each round in one batched call.

``shortcut_rounds`` rounds, even ones vertex to vertex, odd ones between random points along the
path within ``shortcut_max`` [rad]; every candidate segment is checked coarsely (4x the spacing)
and then at ``shortcut_resolution``. A path stops after ``shortcut_patience`` failed or useless
attempts in a row, and a block stops once none of its paths can gain. Keys are per query
(``fold_in(fold_in(key, 1), query_id)``), so a path's result does not depend on its block.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from mjx_reorient.batch.edges import check_segments, check_segments_refined, n_intervals

__all__ = ["shortcut_stage", "dedupe"]


def _compact(path, length, keep):
    """Keep the waypoints where ``keep`` (P,) holds, in order; pad with the last one."""
    p = jnp.arange(path.shape[0])
    keep = keep & (p < length)
    new_len = jnp.sum(keep)
    order = jnp.argsort(jnp.where(keep, p, path.shape[0] + p))
    out = path[order]
    out = jnp.where((p < new_len)[:, None], out, out[jnp.maximum(new_len - 1, 0)])
    return out, new_len.astype(jnp.int32)


def dedupe(path, length, eps: float = 1e-6):
    """Drop waypoints closer than ``eps`` [rad] to their predecessor (keeps the last one)."""
    seg = jnp.linalg.norm(path[1:] - path[:-1], axis=1)
    p = jnp.arange(path.shape[0])
    keep = jnp.concatenate([jnp.ones(1, bool), seg > eps])
    # Keep the goal itself: if it duplicates its predecessor, drop the predecessor instead.
    last = length - 1
    dup_last = ~keep[last] & (last > 0)
    keep = keep.at[last].set(True)
    prev = jnp.max(jnp.where(keep & (p < last), p, 0))
    keep = keep.at[prev].set(jnp.where(dup_last & (prev > 0), False, keep[prev]))
    return _compact(path, length, keep)


class _Proposal(NamedTuple):
    ia: jax.Array
    ta: jax.Array
    ib: jax.Array
    tb: jax.Array
    ca: jax.Array
    cb: jax.Array
    useful: jax.Array
    n: jax.Array


def _propose_shortcut(path, length, key, vertex_mode, cfg, k_sc: int, p_max: int):
    """A random shortcut ``ca -> cb`` of one path: between two vertices or two points on it."""
    seg = jnp.linalg.norm(path[1:] - path[:-1], axis=1)
    e = jnp.arange(p_max - 1)
    seg = jnp.where(e < length - 1, seg, 0.0)
    s = jnp.concatenate([jnp.zeros(1), jnp.cumsum(seg)])
    total = s[jnp.maximum(length - 1, 0)]
    k1, k2, k3, k4 = jax.random.split(key, 4)

    # Vertex mode: vertices i < j - 1.
    i = jax.random.randint(k1, (), 0, jnp.maximum(length - 2, 1))
    j = jax.random.randint(k2, (), i + 2, jnp.maximum(length, i + 3))
    # Point mode: two points within a window of arc length shortcut_max.
    w = jnp.minimum(total, cfg.shortcut_max)
    s0 = jax.random.uniform(k3) * (total - w)
    u = jnp.sort(jax.random.uniform(k4, (2,)))
    snap = cfg.resolution

    def locate(sv):
        ix = jnp.clip(jnp.searchsorted(s, sv, side="right") - 1, 0, jnp.maximum(length - 2, 0))
        ln = seg[ix]
        tt = jnp.where(ln > 0, (sv - s[ix]) / jnp.maximum(ln, 1e-12), 0.0)
        tt = jnp.clip(tt, 0.0, 1.0)
        to_next = (1.0 - tt) * ln < snap
        ix = jnp.where(to_next, ix + 1, ix)
        tt = jnp.where(to_next | (tt * ln < snap), 0.0, tt)
        return ix, tt

    pa, pta = locate(s0 + u[0] * w)
    pb, ptb = locate(s0 + u[1] * w)
    ia = jnp.where(vertex_mode, i, pa)
    ta = jnp.where(vertex_mode, 0.0, pta)
    ib = jnp.where(vertex_mode, j, pb)
    tb = jnp.where(vertex_mode, 0.0, ptb)

    def point(ix, tt):
        nxt = jnp.minimum(ix + 1, p_max - 1)
        return path[ix] + tt * (path[nxt] - path[ix])

    ca = point(ia, ta)
    cb = point(ib, tb)
    interior = jnp.where(tb > 0, ib - ia, ib - ia - 1)
    new_len = (ia + 1) + (ta > 0) + (tb > 0) + (length - (ib + (tb > 0)))
    ell = jnp.linalg.norm(cb - ca)
    useful = (
        (length >= 3)
        & (interior >= 1)
        & (new_len <= p_max)
        & (ell <= cfg.shortcut_max)
        & (ib < length)
    )
    n = n_intervals(ell, 4 * cfg.shortcut_resolution, k_sc)
    return _Proposal(ia, ta, ib, tb, ca, cb, useful, n)


def _apply_shortcut(path, length, prop: _Proposal, ok):
    """Replace the part of the path between ``ca`` and ``cb`` by the straight segment (if ``ok``)."""
    p_max = path.shape[0]
    k = jnp.arange(p_max)
    ea = (prop.ta > 0).astype(jnp.int32)
    eb = (prop.tb > 0).astype(jnp.int32)
    j = prop.ib + eb
    head = prop.ia + 1
    src = jnp.clip(j + (k - head - ea - eb), 0, p_max - 1)
    out = path[src]
    out = jnp.where((k == head + ea)[:, None] & (eb > 0), prop.cb, out)
    out = jnp.where((k == head)[:, None] & (ea > 0), prop.ca, out)
    out = jnp.where((k < head)[:, None], path, out)
    new_len = head + ea + eb + (length - j)
    out = jnp.where((k < new_len)[:, None], out, out[jnp.maximum(new_len - 1, 0)])
    return jnp.where(ok, out, path), jnp.where(ok, new_len, length).astype(jnp.int32)


def _shortcut_block(check, cfg, paths, lengths, keys, rows):
    """``shortcut_rounds`` shortcut rounds of a block of paths (M, P, 7) (keys (M, 2) raw)."""
    p_max = paths.shape[1]
    k_sc = int(math.ceil(cfg.shortcut_max / (4 * cfg.shortcut_resolution) - 1e-9))
    paths, lengths = jax.vmap(dedupe)(paths, lengths)

    def round_(r, c):
        paths, lengths, keys, fails = c
        ks = jax.vmap(lambda k: jax.random.split(jax.random.wrap_key_data(k)))(keys)
        vertex_mode = (r % 2) == 0
        prop = jax.vmap(lambda p, n, k: _propose_shortcut(p, n, k, vertex_mode, cfg, k_sc, p_max))(
            paths, lengths, ks[:, 1]
        )
        # Coarse first (4x the spacing), then the rest of the points of the survivors only.
        live = prop.useful & (fails < cfg.shortcut_patience)
        first = check_segments(
            check, prop.ca, prop.cb, prop.n, k_sc, live, rows, include_start=True
        )
        coarse_ok = live & (first > prop.n)
        fine_hit = check_segments_refined(check, prop.ca, prop.cb, prop.n, k_sc, coarse_ok, rows, 4)
        ok = coarse_ok & ~fine_hit
        paths, lengths = jax.vmap(_apply_shortcut)(paths, lengths, prop, ok)
        fails = jnp.where(ok, 0, fails + 1)
        return paths, lengths, jax.random.key_data(ks[:, 0]), fails

    # Rounds stop early once no path of the block can still gain (each one is a straight line
    # or has failed ``shortcut_patience`` attempts in a row); the result is the same as running
    # all rounds, since such paths never change again.
    def cond(c):
        r, (_, lengths, _, fails) = c
        return (r < cfg.shortcut_rounds) & jnp.any((lengths > 2) & (fails < cfg.shortcut_patience))

    def body(c):
        r, state = c
        return r + 1, round_(r, state)

    fails = jnp.zeros(paths.shape[0], jnp.int32)
    _, (paths, lengths, _, _) = jax.lax.while_loop(
        cond, body, (jnp.int32(0), (paths, lengths, keys, fails))
    )
    return jax.vmap(dedupe)(paths, lengths)


def shortcut_stage(
    check,
    cfg,
    width: int,
    starts,
    goals,
    paths,
    lengths,
    line_free,
    need,
    key_ids,
    base_key,
    block: int | None = None,
):
    """Shortcut the paths where ``need`` holds, ``batch_size`` at a time (compacted first).

    The RRT paths (N, P, 7) are cut to ``width`` waypoints (>= their longest) and the free
    straight lines are put in, so the result holds every found path.
    """
    nq = paths.shape[0]
    paths = paths[:, :width]
    line = jnp.broadcast_to(goals[:, None, :], paths.shape).at[:, 0].set(starts)
    paths = jnp.where(line_free[:, None, None], line, paths)
    lengths = jnp.where(line_free, 2, jnp.where(need, lengths, 0))
    m = min(cfg.shortcut_batch, nq) if block is None else min(block, nq)
    base = jax.random.fold_in(jax.random.wrap_key_data(base_key), 1)
    order = jnp.argsort(~need, stable=True).astype(jnp.int32)
    n_need = jnp.sum(need)
    n_blocks = (n_need + m - 1) // m

    def body(c):
        blk, paths, lengths = c
        pos = blk * m + jnp.arange(m)
        live = pos < n_need
        rows = order[jnp.clip(pos, 0, nq - 1)]
        kd = jax.vmap(lambda i: jax.random.key_data(jax.random.fold_in(base, i)))(key_ids[rows])
        ln = jnp.where(live, lengths[rows], 0)
        p2, l2 = _shortcut_block(check, cfg, paths[rows], ln, kd, rows)
        w = jnp.where(live, rows, nq)
        paths = paths.at[w].set(p2, mode="drop")
        lengths = lengths.at[w].set(l2, mode="drop")
        return blk + 1, paths, lengths

    _, paths, lengths = jax.lax.while_loop(
        lambda c: c[0] < n_blocks, body, (jnp.int32(0), paths, lengths)
    )
    return paths, lengths
