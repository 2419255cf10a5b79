"""The RRT-Connect core of the batched planner: B query slots, refilled, then compacted.

Fixed-capacity trees (B, 2, C, 7) with parent indices, uniform samples within the joint limits,
brute-force nearest neighbours, an extend step of at most ``step`` [rad] (the free prefix is kept
when it is blocked) and a greedy connect of the other tree of at most ``connect_max`` [rad] per
iteration, every edge checked at configurations ``resolution`` apart in one batched call.

The stage runs in *phases* driven by the planner's shell (:func:`rrt_init`, :func:`rrt_phase`,
:func:`rrt_shrink`). A phase of B slots iterates; every ``refill_every`` iterations the finished
slots hand their paths out (ancestor look-up by pointer doubling) and take the next queries from
the queue on the device. Once the queue is empty and at most a quarter of the slots still run, the phase
ends and the running slots are gathered into a smaller batch (``B / 4**k``, at least
``compact_min``: a few bucketed shapes, each compiled once), so the tail of slow queries costs
what its own slots need instead of a full batch's tree operations.

A query's result depends only on its key (``fold_in(key, query_id)``), its start/goal and its
context, not on its slot or the batch size: compaction moves slots, never changes them, so the
compacted planner takes the same decisions (iterations, waypoints) as the uncompacted one; the
waypoints agree to float32 round-off (XLA may evaluate a row's arithmetic differently at another
batch shape), which can move a path's 0.05 rad resampled length by a step (BENCHMARKS.md: 17 of
2,048 costs).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from mjx_reorient.batch.edges import check_segments, n_intervals

__all__ = ["RRTState", "rrt_init", "rrt_phase", "rrt_shrink", "slot_sizes"]

EMPTY, RUNNING, SOLVED, FAILED = 0, 1, 2, 3


class _Slots(NamedTuple):
    """The B RRT-Connect slots: tree 0 grows from the start, tree 1 from the goal."""

    nodes: jax.Array  # (B, 2, C, 7)
    parent: jax.Array  # (B, 2, C) int32, root's parent is itself
    depth: jax.Array  # (B, 2, C) int32
    count: jax.Array  # (B, 2) int32
    key: jax.Array  # (B, 2) uint32 raw key data
    it: jax.Array  # (B,) int32 iterations done
    qid: jax.Array  # (B,) int32 queue position, -1 = none
    status: jax.Array  # (B,) int32
    conn: jax.Array  # (B, 2) int32 connecting node of each tree

    @property
    def qid_rows(self) -> jax.Array:
        """(B,) queue row of each slot's query (0 for empty slots, whose checks are inactive)."""
        return jnp.maximum(self.qid, 0)


def _nearest(tree, count, q):
    """Index (B,) of the node of ``tree`` (B, C, 7) nearest to ``q`` (B, 7) among ``count``."""
    d2 = jnp.sum((tree - q[:, None, :]) ** 2, axis=-1)
    idx = jnp.arange(tree.shape[1])
    d2 = jnp.where(idx[None, :] < count[:, None], d2, jnp.inf)
    return jnp.argmin(d2, axis=1).astype(jnp.int32)


def _add_node(st: _Slots, tree, q, parent, mask) -> tuple[_Slots, jax.Array]:
    b = jnp.arange(st.nodes.shape[0])
    cap = st.nodes.shape[2]
    idx = st.count[b, tree]
    mask = mask & (idx < cap)
    w = jnp.where(mask, idx, cap)  # out of bounds -> dropped
    nodes = st.nodes.at[b, tree, w].set(q, mode="drop")
    par = st.parent.at[b, tree, w].set(parent, mode="drop")
    dep = st.depth.at[b, tree, w].set(st.depth[b, tree, parent] + 1, mode="drop")
    count = st.count.at[b, tree].add(mask.astype(jnp.int32))
    return st._replace(nodes=nodes, parent=par, depth=dep, count=count), mask


def _steer(tree, count, target, max_step: float, res: float, k_max: int):
    """Steer from the nearest node of ``tree`` (B, C, 7) towards ``target`` (B, 7).

    Returns ``(near (B,), q_near (B, 7), q_tgt (B, 7), n_intervals (B,), scale (B,))``: the
    nearest node among the first ``count`` (B,), the point at most ``max_step`` [rad] from it
    towards the target, the number of check intervals at ``res`` (at most ``k_max``), and the
    fraction of the way to the target that ``q_tgt`` covers (1 when the target is in reach).
    """
    near = _nearest(tree, count, target)
    q_near = tree[jnp.arange(tree.shape[0]), near]
    d = target - q_near
    dist = jnp.linalg.norm(d, axis=1)
    scale = jnp.minimum(1.0, max_step / jnp.maximum(dist, 1e-9))
    return near, q_near, q_near + scale[:, None] * d, n_intervals(dist * scale, res, k_max), scale


def _rrt_iteration(st: _Slots, cfg, check, lower, upper) -> _Slots:
    """One RRT-Connect iteration of every running slot (extend one tree, connect the other)."""
    bsz = st.nodes.shape[0]
    b = jnp.arange(bsz)
    k_e = int(math.ceil(cfg.step / cfg.resolution - 1e-9))
    k_c = int(math.ceil(cfg.connect_max / cfg.resolution - 1e-9))
    running = st.status == RUNNING
    keys = jax.vmap(lambda k: jax.random.split(jax.random.wrap_key_data(k)))(st.key)
    new_key = jax.random.key_data(keys[:, 0])
    u = jax.vmap(lambda k: jax.random.uniform(k, (7,)))(keys[:, 1])
    q_rand = lower + (upper - lower) * u

    ta = st.it % 2
    tb = 1 - ta
    near_a, q_near, q_tgt, n1, _ = _steer(
        st.nodes[b, ta], st.count[b, ta], q_rand, cfg.step, cfg.resolution, k_e
    )
    free1 = check_segments(check, q_near, q_tgt, n1, k_e, running, st.qid_rows) - 1
    q_new = q_near + (free1 / n1)[:, None] * (q_tgt - q_near)
    new_idx = st.count[b, ta]
    st, added = _add_node(st, ta, q_new, near_a, running & (free1 > 0))

    near_b, q_nb, q_tgt2, n2, scale2 = _steer(
        st.nodes[b, tb], st.count[b, tb], q_new, cfg.connect_max, cfg.resolution, k_c
    )
    first2 = check_segments(check, q_nb, q_tgt2, n2, k_c, added, st.qid_rows)
    reached = added & (first2 > n2) & (scale2 >= 1.0)
    free2 = first2 - 1
    q_new2 = q_nb + (free2 / n2)[:, None] * (q_tgt2 - q_nb)
    st, _ = _add_node(st, tb, q_new2, near_b, added & ~reached & (free2 > 0))

    conn = st.conn.at[b, ta].set(jnp.where(reached, new_idx, st.conn[b, ta]))
    conn = conn.at[b, tb].set(jnp.where(reached, near_b, conn[b, tb]))
    it = st.it + running.astype(jnp.int32)
    status = jnp.where(
        reached, SOLVED, jnp.where(running & (it >= cfg.max_iters), FAILED, st.status)
    )
    return st._replace(
        key=jnp.where(running[:, None], new_key, st.key), it=it, status=status, conn=conn
    )


def _ancestors(parent, leaf, dist, nbits: int):
    """Ancestor of ``leaf`` at distance ``dist`` (P,) in a tree given by ``parent`` (C,)."""
    cur = jnp.full(dist.shape, leaf, dtype=jnp.int32)
    jump = parent
    for k in range(nbits):
        cur = jnp.where((dist >> k) & 1, jump[cur], cur)
        jump = jump[jump]
    return cur


def _extract_path(nodes, parent, depth, conn, p_max: int):
    """Root-to-root path (P, 7) and its waypoint count through the connecting nodes of one slot."""
    nbits = max(1, int(math.ceil(math.log2(nodes.shape[1] + 1))))
    d0 = depth[0, conn[0]]
    d1 = depth[1, conn[1]]
    p = jnp.arange(p_max, dtype=jnp.int32)
    anc0 = _ancestors(parent[0], conn[0], jnp.clip(d0 - p, 0), nbits)
    anc1 = _ancestors(parent[1], conn[1], jnp.clip(p - d0 - 1, 0), nbits)
    path = jnp.where((p <= d0)[:, None], nodes[0, anc0], nodes[1, anc1])
    length = d0 + d1 + 2
    path = jnp.where((p < length)[:, None], path, path[length - 1])
    return path, length


class RRTState(NamedTuple):
    """The RRT stage between phases; every leaf has a leading (per-device) axis."""

    slots: _Slots
    """The B query slots."""
    nxt: jax.Array
    """(1,) int32 next queue position to hand out."""
    order: jax.Array
    """(N,) int32 queue rows of the queries that need RRT first (stable order)."""
    n_rrt: jax.Array
    """(1,) int32 queries that need RRT."""
    paths: jax.Array
    """(N, P, 7) root-to-root paths of the finished queries."""
    lengths: jax.Array
    """(N,) int32 waypoints (0: not solved)."""
    iters: jax.Array
    """(N,) int32 iterations used."""
    solved: jax.Array
    """(N,) bool."""

    def n_running(self) -> jax.Array:
        """(1,) int32 slots still running."""
        return jnp.sum(self.slots.status == RUNNING, keepdims=True).astype(jnp.int32)


def slot_sizes(batch_size: int, compact_min: int) -> list[int]:
    """The slot batches the compacted tail uses: ``batch_size / 4**k`` down to ``compact_min``.

    Steps of 4 keep the compilations few (one phase and one shrink per size)."""
    sizes = [int(batch_size)]
    while compact_min > 0 and sizes[-1] // 4 >= compact_min:
        sizes.append(sizes[-1] // 4)
    return sizes


def rrt_init(cfg, starts, need, batch: int) -> RRTState:
    """An empty state of ``batch`` slots and the queue of the queries where ``need`` holds."""
    nq = starts.shape[0]
    cap = cfg.max_iters + 1
    p_max = 2 * cap
    st = _Slots(
        nodes=jnp.zeros((batch, 2, cap, 7), starts.dtype),
        parent=jnp.zeros((batch, 2, cap), jnp.int32),
        depth=jnp.zeros((batch, 2, cap), jnp.int32),
        count=jnp.ones((batch, 2), jnp.int32),
        key=jnp.zeros((batch, 2), jnp.uint32),
        it=jnp.zeros(batch, jnp.int32),
        qid=jnp.full(batch, -1, jnp.int32),
        status=jnp.full(batch, EMPTY, jnp.int32),
        conn=jnp.zeros((batch, 2), jnp.int32),
    )
    return RRTState(
        slots=st,
        nxt=jnp.zeros(1, jnp.int32),
        order=jnp.argsort(~need, stable=True).astype(jnp.int32),
        n_rrt=jnp.sum(need, keepdims=True).astype(jnp.int32),
        paths=jnp.zeros((nq, p_max, 7), starts.dtype),
        lengths=jnp.zeros(nq, jnp.int32),
        iters=jnp.zeros(nq, jnp.int32),
        solved=jnp.zeros(nq, bool),
    )


def rrt_phase(check, cfg, lower, upper, starts, goals, key_ids, base_key, state, low: int):
    """Iterate, harvest and refill until the queue is empty and at most ``low`` slots run.

    Args:
        check: the bound checker ``check(Q, active, rows)``.
        cfg: the planner's config.
        lower, upper: (7,) joint limits [rad] for sampling.
        starts, goals: (N, 7) queue of queries; ``key_ids`` (N,) their random-stream ids.
        base_key: raw key data of the attempt.
        state: an :class:`RRTState`.
        low: static; 0 runs to the end.
    """
    nq = starts.shape[0]
    base = jax.random.wrap_key_data(base_key)
    order, n_rrt = state.order, state.n_rrt[0]
    p_max = state.paths.shape[1]

    def refill(st, nxt):
        empty = st.status == EMPTY
        rank = jnp.cumsum(empty) - 1
        pos = nxt + rank
        has = empty & (pos < n_rrt)
        q = jnp.where(has, order[jnp.clip(pos, 0, nq - 1)], 0)
        nodes = st.nodes.at[:, 0, 0].set(jnp.where(has[:, None], starts[q], st.nodes[:, 0, 0]))
        nodes = nodes.at[:, 1, 0].set(jnp.where(has[:, None], goals[q], nodes[:, 1, 0]))
        kd = jax.vmap(lambda i: jax.random.key_data(jax.random.fold_in(base, i)))(key_ids[q])
        st = st._replace(
            nodes=nodes,
            count=jnp.where(has[:, None], 1, st.count),
            key=jnp.where(has[:, None], kd, st.key),
            it=jnp.where(has, 0, st.it),
            qid=jnp.where(has, q, st.qid),
            status=jnp.where(has, RUNNING, st.status),
        )
        return st, jnp.minimum(nxt + jnp.sum(empty), n_rrt)

    def harvest(st, out):
        done = (st.status == SOLVED) | (st.status == FAILED)
        paths, lengths = jax.vmap(lambda n, p, d, c: _extract_path(n, p, d, c, p_max))(
            st.nodes, st.parent, st.depth, st.conn
        )
        w = jnp.where(done, st.qid, nq)
        solved = st.status == SOLVED
        o_path, o_len, o_it, o_ok = out
        o_path = o_path.at[w].set(paths, mode="drop")
        o_len = o_len.at[w].set(jnp.where(solved, lengths, 0), mode="drop")
        o_it = o_it.at[w].set(st.it, mode="drop")
        o_ok = o_ok.at[w].set(solved, mode="drop")
        st = st._replace(status=jnp.where(done, EMPTY, st.status), qid=jnp.where(done, -1, st.qid))
        return st, (o_path, o_len, o_it, o_ok)

    def cond(c):
        st, nxt, _ = c
        return (nxt < n_rrt) | (jnp.sum(st.status == RUNNING) > low)

    def body(c):
        st, nxt, out = c
        st = jax.lax.fori_loop(
            0, cfg.refill_every, lambda _, s: _rrt_iteration(s, cfg, check, lower, upper), st
        )
        st, out = harvest(st, out)
        st, nxt = refill(st, nxt)
        return st, nxt, out

    st, nxt = refill(state.slots, state.nxt[0])
    out = (state.paths, state.lengths, state.iters, state.solved)
    st, nxt, out = jax.lax.while_loop(cond, body, (st, nxt, out))
    return state._replace(
        slots=st, nxt=nxt[None], paths=out[0], lengths=out[1], iters=out[2], solved=out[3]
    )


def rrt_shrink(state: RRTState, batch: int) -> RRTState:
    """The running slots gathered into ``batch`` slots (at least as many as run; order kept)."""
    st = state.slots
    keep = jnp.argsort(st.status != RUNNING, stable=True)[:batch]
    return state._replace(slots=jax.tree.map(lambda x: x[keep], st))
