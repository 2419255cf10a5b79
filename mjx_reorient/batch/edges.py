"""Batched edge checks of the planner: segments at equal intervals, packed into few calls.

Every function takes the planner's bound checker ``check(Q, active, rows)`` (``rows`` (N,) the
query each configuration belongs to, see :mod:`~mjx_reorient.batch.backends`) and the query
``rows`` (S,) of its segments; pure JAX, jitted by the planner's stages.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["check_segments", "check_segments_refined", "check_edges_packed", "n_intervals"]


def check_segments(check, a, b, n, k_max: int, active, rows, include_start: bool = False):
    """Check S segments at ``n`` equal intervals each, in one batched call.

    The points are ``a + (k / n) (b - a)`` for ``k = 1..n`` (``k = 0..n`` with ``include_start``).

    Args:
        check: the bound batched checker ``check(Q, active, rows)``.
        a, b: (S, 7) segment ends.
        n: (S,) int32 intervals per segment, 1 <= n <= k_max.
        k_max: static upper bound of ``n``.
        active: (S,) bool; inactive segments are not checked.
        rows: (S,) int32 query of each segment.
        include_start: also check ``a`` itself.

    Returns:
        (S,) int32: the first colliding ``k``, or ``n + 1`` when every point is free.
    """
    k0 = 0 if include_start else 1
    ks = jnp.arange(k0, k_max + 1, dtype=jnp.int32)
    s = a.shape[0]
    mask = active[:, None] & (ks[None, :] <= n[:, None])
    t = jnp.minimum(ks[None, :] / jnp.maximum(n[:, None], 1), 1.0)
    pts = a[:, None, :] + t[..., None] * (b - a)[:, None, :]
    pr = jnp.broadcast_to(rows[:, None], mask.shape).reshape(-1)
    coll = check(pts.reshape(-1, a.shape[1]), mask.reshape(-1), pr).reshape(s, ks.shape[0]) & mask
    first = ks[jnp.argmax(coll, axis=1)]
    return jnp.where(coll.any(axis=1), first, n + 1)


def _refine(m, skip: int):
    """Index ``k`` of the ``m``-th point (1-based) of a ``skip``-fold refinement that leaves out the
    multiples of ``skip`` (the points a coarse pass checked already)."""
    return m + (m - 1) // (skip - 1)


def check_segments_refined(check, a, b, n, k_max: int, active, rows, skip: int):
    """Second, fine pass over segments a coarse pass of ``n`` intervals found free.

    Checks the points ``a + (k / (skip n)) (b - a)`` for ``k = 1..skip n - 1`` that are not
    multiples of ``skip``, so both passes together check every ``k / (skip n)``.

    Args:
        a, b: (S, 7) segment ends.
        n: (S,) int32 coarse intervals, 1 <= n <= k_max.
        k_max: static upper bound of ``n``.
        active: (S,) bool segments to check.
        rows: (S,) int32 query of each segment.
        skip: refinement factor >= 2.

    Returns:
        (S,) bool, True when a fine point collides.
    """
    ms = jnp.arange(1, (skip - 1) * k_max + 1, dtype=jnp.int32)
    s = a.shape[0]
    mask = active[:, None] & (ms[None, :] <= (skip - 1) * n[:, None])
    t = _refine(ms, skip)[None, :] / (skip * jnp.maximum(n[:, None], 1))
    t = jnp.minimum(t, 1.0)
    pts = a[:, None, :] + t[..., None] * (b - a)[:, None, :]
    pr = jnp.broadcast_to(rows[:, None], mask.shape).reshape(-1)
    coll = check(pts.reshape(-1, a.shape[1]), mask.reshape(-1), pr).reshape(s, ms.shape[0]) & mask
    return coll.any(axis=1)


def check_edges_packed(check, a, b, n, active, rows, capacity: int, skip: int = 0):
    """Check E edges (points ``k = 1..n``) packed densely into calls of ``capacity`` points.

    Each pass takes the unchecked edges in order while their points fit; an edge is always checked
    whole in one pass, so the result of an edge does not depend on the others.

    Args:
        a, b: (E, 7) edge ends.
        n: (E,) int32 intervals per edge, 1 <= n and n * max(1, skip - 1) <= capacity.
        active: (E,) bool edges to check.
        rows: (E,) int32 query of each edge.
        capacity: static points per collision call.
        skip: 0 checks ``k / n`` for ``k = 1..n``; ``skip >= 2`` is the fine pass after a coarse
            one: the points ``k / (skip n)``, ``k = 1..skip n - 1``, that are not multiples of
            ``skip``.

    Returns:
        (E,) bool, True when some point of the edge collides (False for inactive edges).
    """
    e = a.shape[0]
    div = n * skip if skip else n
    n = jnp.where(active, n * (skip - 1) if skip else n, 0)
    f = jnp.arange(capacity, dtype=jnp.int32)

    def cond(c):
        todo, _ = c
        return todo.any()

    def body(c):
        todo, blocked = c
        cum = jnp.cumsum(jnp.where(todo, n, 0))
        take = todo & (cum <= capacity)
        ni = jnp.where(take, n, 0)
        cum_t = jnp.cumsum(ni)
        total = cum_t[-1]
        edge = jnp.clip(jnp.searchsorted(cum_t, f, side="right"), 0, e - 1)
        k = f - (cum_t[edge] - ni[edge]) + 1
        if skip:
            k = _refine(k, skip)
        t = jnp.minimum(k / jnp.maximum(div[edge], 1), 1.0)
        pts = a[edge] + t[:, None] * (b[edge] - a[edge])
        valid = f < total
        coll = check(pts, valid, rows[edge]) & valid
        hit = jnp.zeros(e, bool).at[edge].max(coll)
        return todo & ~take, blocked | hit

    _, blocked = jax.lax.while_loop(cond, body, (active & (n > 0), jnp.zeros(e, bool)))
    return blocked


def n_intervals(length, res, k_max):
    """Intervals (int32, in [1, k_max]) that split ``length`` [rad] into pieces <= ``res``."""
    return jnp.clip(jnp.ceil(length / res), 1, k_max).astype(jnp.int32)
