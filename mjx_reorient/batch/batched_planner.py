"""A vectorized RRT-Connect that solves many joint-space planning queries at once (PCE labels).

Every collision check goes through ONE batched function ``check_fn(Q, active) -> collides``
(``Q`` (N, 7) arm configurations in [rad], ``active`` (N,) bool, result (N,) bool, True = in
collision; rows with ``active == False`` are padding and must come back False), a
:class:`CheckFn` whose parameters (a scene index, kernel arrays) are an argument of the jitted
planner. Two backends build it:

* :func:`mujoco_check_fn` (CPU): MuJoCo C through a host callback into
  ``CollisionChecker.is_valid_batch``; only the active rows are checked, so padding is free.
* :func:`kernel_check_fn` (GPU): a jittable sphere kernel (``collision_mjx.check_config``)
  vmapped over the rows, in blocks of ``block`` rows to bound memory.

The same jitted planner runs on both. A call to :meth:`BatchedPlanner.plan` runs four jitted
stages on the device:

1. *Straight lines*: the start, the goal and the straight start-goal segment of every query are
   checked, the segment coarsely and then at ``validate_resolution`` (packed into a flat buffer,
   so each costs only its own points). A query whose start or
   goal collides fails at once; one whose line is free is solved with the 2-waypoint path.
2. *RRT-Connect* over ``batch_size`` query slots: fixed-capacity trees (B, 2, C, 7) with parent
   indices, uniform samples within the joint limits, brute-force nearest neighbours, an extend step
   of at most ``step`` [rad] (the free prefix is kept when it is blocked) and a greedy connect of
   the other tree of at most ``connect_max`` [rad] per iteration, every edge checked at interpolated
   configurations ``resolution`` apart in one batched call. Every ``refill_every`` iterations the
   finished slots hand their paths out (ancestor look-up by pointer doubling) and take the next
   queries from a queue on the device, so no slot waits for the slowest query. A query still
   unsolved after ``max_iters`` iterations fails.
3. *Shortcutting*: ``shortcut_rounds`` rounds of random shortcuts, vertex-to-vertex and between
   random points along the path, each checked in one batched call.
4. *Validation*: every edge of every path is re-checked at ``validate_resolution`` [rad] (0.01)
   with the same checker; a query whose path fails is planned again with a fresh key (RRT only, at
   most ``max_attempts`` times) and otherwise reported failed; it is never returned as valid.

Randomness is per query: the key of query ``i`` is ``fold_in(key, query_ids[i])``, split for
every draw. A query's result therefore depends only on the key, its id and its start/goal, not on
the batch size, the other queries or the refill schedule (the collision checks are exact per
configuration). That makes the queries data parallel: with a ``mesh`` (``sharding.query_mesh``)
the queue is split over the mesh's devices and every stage runs per device under ``shard_map``,
with ``batch_size`` slots on each device, and the results equal those of one device. Costs are
the paper's (:mod:`mjx_reorient.motion.costs`), computed on the host in float64 from the returned paths.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental.buffer_callback import buffer_callback

from mjx_reorient.batch import sharding
from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion import costs
from mjx_reorient.world.robot import FINGER_MAX, JOINT_LOWER, JOINT_UPPER

__all__ = [
    "CheckFn",
    "BatchedPlannerConfig",
    "BatchedPlanResult",
    "BatchedPlanner",
    "Status",
    "mujoco_check_fn",
    "kernel_check_fn",
    "make_check_fn",
    "resolve_backend",
    "check_segments",
    "check_edges_packed",
    "check_segments_refined",
    "dense_path_valid",
    "path_lengths_and_costs",
]


class CheckFn(NamedTuple):
    """The one batched collision checker: ``fn(params, Q, active) -> collides``.

    ``Q`` (N, 7) float32 arm configurations in [rad], ``active`` (N,) bool (False rows are padding
    and come back False), result (N,) bool, True = in collision. ``params`` is a pytree handed to
    the jitted planner as an argument, so another scene of the same shapes (a scene index on the
    CPU backend, kernel arrays on the GPU) reuses the compiled planner.
    """

    fn: Callable
    """``fn(params, Q, active) -> (N,) bool``; jittable."""
    params: Any
    """Pytree of arrays passed to ``fn``."""
    backend: str = "custom"
    """``"cpu"`` (MuJoCo C), ``"gpu"`` (sphere kernel) or ``"custom"``."""

    def __call__(self, q, active):
        return self.fn(self.params, q, active)

    @staticmethod
    def from_function(f: Callable) -> CheckFn:
        """Wrap a jittable ``f(Q, active) -> collides`` without parameters."""
        return CheckFn(lambda _p, q, a: f(q, a), jnp.zeros((), jnp.int32))


class Status:
    """Per-query outcome codes of :class:`BatchedPlanResult` (``status`` field)."""

    OK = 0
    """Solved; the path passed the dense validation."""
    ENDPOINT_COLLISION = 1
    """The start or goal configuration is in collision (failed without planning)."""
    ITERATION_LIMIT = 2
    """RRT-Connect found no path within ``max_iters`` iterations."""
    DENSE_CHECK_FAILED = 3
    """Every attempt's path failed the dense validation."""


@dataclass(frozen=True)
class BatchedPlannerConfig:
    """Settings of :class:`BatchedPlanner`."""

    batch_size: int = 1024
    """Number of query slots B that RRT-Connect works on at once."""
    max_iters: int = 200
    """RRT-Connect iterations per query before it is reported failed (cost 20)."""
    step: float = 1.0
    """Longest extend step in [rad] (L2 over the 7 arm joints)."""
    connect_max: float = 2.0
    """Longest connect segment per iteration in [rad]."""
    resolution: float = 0.02
    """Largest spacing in [rad] of the configurations checked along an edge while planning."""
    refill_every: int = 4
    """Iterations between handing out finished slots and refilling them with queued queries."""
    shortcut_rounds: int = 40
    """Random shortcut attempts per path (even rounds vertex to vertex, odd ones between points)."""
    shortcut_batch: int = 4096
    """Paths shortcut together (the stage loops over blocks of this many). One block usually
    holds every path that needs shortcutting (most labels are straight lines); on a GPU a round
    costs about the same for 100 paths as for 4096."""
    shortcut_patience: int = 12
    """A path stops shortcutting after this many attempts in a row that failed or gained nothing."""
    shortcut_max: float = 2.0
    """Longest shortcut segment in [rad]."""
    shortcut_resolution: float = 0.01
    """Spacing in [rad] of the checks along shortcut segments. Shortcuts pull the path tight
    against obstacles, where a coarse check misses grazing contacts, so this is finer."""
    validate_resolution: float = 0.01
    """Spacing in [rad] of the final dense check of every returned path."""
    max_attempts: int = 3
    """Plans per query when a path fails the dense check (later ones use RRT with a new key)."""
    check_block: int = 65536
    """Most configurations per packed collision call (straight lines, validation); >= 2048."""

    def __post_init__(self):
        ints = (
            "batch_size",
            "max_iters",
            "refill_every",
            "max_attempts",
            "shortcut_patience",
            "shortcut_batch",
        )
        for name in ints:
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise InvalidConfig(
                    f"BatchedPlannerConfig.{name} must be a positive integer, got {v!r}"
                )
        if not isinstance(self.shortcut_rounds, (int, np.integer)) or self.shortcut_rounds < 0:
            raise InvalidConfig(
                f"BatchedPlannerConfig.shortcut_rounds must be >= 0, got {self.shortcut_rounds!r}"
            )
        for name in (
            "step",
            "connect_max",
            "resolution",
            "shortcut_max",
            "shortcut_resolution",
            "validate_resolution",
        ):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise InvalidConfig(
                    f"BatchedPlannerConfig.{name} must be a positive number of rad, got {v!r}"
                )
        if self.resolution > costs.RESAMPLE_STEP:
            raise InvalidConfig(
                f"BatchedPlannerConfig.resolution must be <= {costs.RESAMPLE_STEP} rad, got {self.resolution}"
            )
        if self.validate_resolution > self.resolution:
            raise InvalidConfig(
                f"BatchedPlannerConfig.validate_resolution ({self.validate_resolution}) must be <= "
                f"resolution ({self.resolution})"
            )
        if not isinstance(self.check_block, (int, np.integer)) or self.check_block < 2048:
            raise InvalidConfig(
                f"BatchedPlannerConfig.check_block must be an integer >= 2048, got {self.check_block!r}"
            )

    def to_dict(self) -> dict:
        """The settings as a JSON-ready dict."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class BatchedPlanResult:
    """Outcome of :meth:`BatchedPlanner.plan` for N queries.

    Attributes:
        success: (N,) bool, a valid path was found.
        cost: (N,) float, the paper's cost ``0.1 * path_len`` or 20 on failure.
        path_len: (N,) int, waypoints of the path resampled at ``costs.RESAMPLE_STEP`` (0 on failure).
        iterations: (N,) int, RRT-Connect iterations used (0 for a free straight line), summed
            over attempts.
        status: (N,) int8, a :class:`Status` code.
        paths: (N, L, 7) float64 joint paths in [rad], padded by repeating the last waypoint;
            L is the longest path of the batch.
        lengths: (N,) int, waypoints of each path (0 on failure).
        timing: seconds per stage (``straight_s``, ``rrt_s``, ``shortcut_s``, ``validate_s``,
            ``host_s``, ``total_s``) and ``compile_s`` spent compiling during this call.
        n_replanned: queries planned again after a path failed the dense check.
    """

    success: np.ndarray
    cost: np.ndarray
    path_len: np.ndarray
    iterations: np.ndarray
    status: np.ndarray
    paths: np.ndarray
    lengths: np.ndarray
    timing: dict = field(default_factory=dict)
    n_replanned: int = 0

    def __len__(self) -> int:
        return len(self.success)

    def path(self, i: int) -> np.ndarray | None:
        """(lengths[i], 7) path of query ``i``, or None if it failed."""
        if not self.success[i]:
            return None
        return self.paths[i, : self.lengths[i]]

    def to_dict(self) -> dict:
        """Summary numbers (JSON-ready) of the batch."""
        n = len(self)
        return {
            "n": n,
            "success_rate": float(np.mean(self.success)) if n else 0.0,
            "mean_cost": float(np.mean(self.cost)) if n else 0.0,
            "mean_iterations": float(np.mean(self.iterations)) if n else 0.0,
            "straight": int(np.sum(self.success & (self.iterations == 0))),
            "status_counts": {
                name: int(np.sum(self.status == getattr(Status, name)))
                for name in ("OK", "ENDPOINT_COLLISION", "ITERATION_LIMIT", "DENSE_CHECK_FAILED")
            },
            "n_replanned": self.n_replanned,
            "timing": dict(self.timing),
        }


# ----------------------------------------------------------------------------------------------
# Collision-check backends


def mujoco_check_fn(checkers, lower=JOINT_LOWER, upper=JOINT_UPPER) -> CheckFn:
    """The CPU backend: MuJoCo C through a host callback.

    Args:
        checkers: one object, or a list of them, with ``is_valid_batch(Q (M, 7) float64) -> (M,)
            bool`` (True = free), e.g. ``mjx_reorient.motion.collision.CollisionChecker``. ``params`` is
            the index of the checker to use (0 by default; pass another to ``plan``).
        lower, upper: (7,) joint limits in [rad]; the float32 configurations are clipped into them
            (float32 round-off can put a configuration at a limit 1e-7 rad outside it).

    Returns:
        A :class:`CheckFn`; only rows with ``active`` set reach MuJoCo.

    On CPU devices the call is a ``buffer_callback`` that hands MuJoCo XLA's own host buffers;
    ``jax.pure_callback`` (used on other platforms) first copies its arguments onto CPU device 0,
    and with several CPU devices (a sharded planner) that copy can wait forever behind device 0's
    own computation. The callbacks of a sharded planner's devices run concurrently on host
    threads, while a checker owns one ``MjData`` (and a ``mujoco.batch``, multithreaded itself),
    so calls into a checker are serialized by a lock.
    """
    checkers = list(checkers) if isinstance(checkers, (list, tuple)) else [checkers]
    locks = [threading.Lock() for _ in checkers]
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)

    def host(index, q, active):
        q = np.asarray(q)
        active = np.asarray(active, dtype=bool)
        out = np.zeros(len(q), dtype=bool)
        idx = np.flatnonzero(active)
        if len(idx):
            i = int(index)
            qa = np.clip(q[idx].astype(np.float64), lo, hi)
            with locks[i]:
                valid = np.asarray(checkers[i].is_valid_batch(qa), dtype=bool)
            out[idx] = ~valid
        return out

    def host_into(_ctx, out, index, q, active):
        np.asarray(out)[...] = host(np.asarray(index), np.asarray(q), np.asarray(active))

    def fn(index, q, active):
        shape = jax.ShapeDtypeStruct((q.shape[0],), jnp.bool_)
        on_cpu = buffer_callback(host_into, shape, vmap_method="sequential")

        def elsewhere(i, x, a):
            return jax.pure_callback(host, shape, i, x, a, vmap_method="sequential")

        return jax.lax.platform_dependent(index, q, active, cpu=on_cpu, default=elsewhere)

    return CheckFn(fn, jnp.zeros((), jnp.int32), "cpu")


def kernel_check_fn(
    check_config, params, finger: float = FINGER_MAX, chunk: int = 16384, compact: bool = True
) -> CheckFn:
    """The GPU backend: a jittable per-configuration kernel vmapped over the rows.

    With ``compact`` the active rows are gathered to the front and only ``ceil(n_active / chunk)``
    chunks of ``chunk`` rows are evaluated (a loop with a data-dependent trip count), so the cost
    follows the real work: padding rows, finished query slots and points beyond a short edge cost
    nothing, as they do on the CPU backend.

    Args:
        check_config: ``check_config(params, q (7,), finger, attach_T) -> (collides, signed_distance)``
            (``mjx_reorient.batch.collision_mjx.check_config``).
        params: the kernel's parameter pytree (``collision_mjx.make_sphere_kernel(scene)``).
        finger: opening of each finger in [m] during the motion.
        chunk: rows evaluated per kernel call (bounds memory).
        compact: skip inactive rows (else every row is evaluated, in ``lax.map`` chunks).

    Returns:
        A :class:`CheckFn` whose ``params`` are the kernel's arrays.
    """

    def fn(p, q, active):
        one = jax.vmap(lambda x: check_config(p, x, finger, None)[0])
        n = q.shape[0]
        c = min(chunk, n)
        nb = -(-n // c)
        if not compact:
            pad = nb * c - n
            qp = jnp.concatenate([q, jnp.broadcast_to(q[:1], (pad, q.shape[1]))]) if pad else q
            out = jax.lax.map(one, qp.reshape(nb, c, q.shape[1])).reshape(-1)[:n]
            return out & active
        idx = jnp.nonzero(active, size=nb * c, fill_value=0)[0]
        n_act = jnp.sum(active)
        qc = q[idx]

        def body(i, out):
            seg = jax.lax.dynamic_slice_in_dim(qc, i * c, c)
            return jax.lax.dynamic_update_slice_in_dim(out, one(seg), i * c, 0)

        out = jax.lax.fori_loop(0, (n_act + c - 1) // c, body, jnp.zeros(nb * c, bool))
        live = jnp.arange(nb * c) < n_act
        res = jnp.zeros(n, bool).at[jnp.where(live, idx, n)].set(out, mode="drop")
        return res & active

    return CheckFn(fn, params, "gpu")


def resolve_backend(backend: str = "auto") -> str:
    """``"cpu"`` or ``"gpu"``; ``"auto"`` is ``"gpu"`` when ``jax.default_backend()`` is a GPU.

    Raises:
        InvalidConfig: an unknown backend name.
    """
    if backend == "auto":
        return "gpu" if jax.default_backend() in ("gpu", "cuda", "rocm") else "cpu"
    if backend not in ("cpu", "gpu"):
        raise InvalidConfig(f"backend: {backend!r} not known; valid backends: 'auto', 'cpu', 'gpu'")
    return backend


def make_check_fn(
    scene,
    backend: str = "auto",
    padding: float | None = None,
    finger: float = FINGER_MAX,
) -> CheckFn:
    """Build the collision backend for ``scene``: ``"cpu"`` (MuJoCo C), ``"gpu"`` (sphere kernel).

    Args:
        scene: the :class:`~mjx_reorient.world.scene.Scene`; the object rests where ``scene.data`` has
            it and counts as an obstacle.
        backend: ``"cpu"``, ``"gpu"`` or ``"auto"`` (:func:`resolve_backend`).
        padding: safety padding in [m]; default: each backend's own default.
        finger: opening of each finger in [m] (both backends), fingers open by default.

    Raises:
        InvalidConfig: an unknown backend name.
    """
    backend = resolve_backend(backend)
    if backend == "cpu":
        from mjx_reorient.motion import collision

        pad = collision.DEFAULT_PADDING if padding is None else padding
        return mujoco_check_fn(
            collision.CollisionChecker(scene, padding=pad, finger_opening=2 * finger)
        )
    from mjx_reorient.batch import collision_mjx

    kw = {} if padding is None else {"padding": padding}
    params = collision_mjx.make_sphere_kernel(scene, **kw)
    return kernel_check_fn(collision_mjx.check_config, params, finger)


# ----------------------------------------------------------------------------------------------
# Pure JAX cores


def check_segments(check_fn: CheckFn, a, b, n, k_max: int, active, include_start: bool = False):
    """Check S segments at ``n`` equal intervals each, in one batched call.

    The points are ``a + (k / n) (b - a)`` for ``k = 1..n`` (``k = 0..n`` with ``include_start``).

    Args:
        check_fn: the batched checker.
        a, b: (S, 7) segment ends.
        n: (S,) int32 intervals per segment, 1 <= n <= k_max.
        k_max: static upper bound of ``n``.
        active: (S,) bool; inactive segments are not checked.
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
    coll = check_fn(pts.reshape(-1, a.shape[1]), mask.reshape(-1)).reshape(s, ks.shape[0]) & mask
    first = ks[jnp.argmax(coll, axis=1)]
    return jnp.where(coll.any(axis=1), first, n + 1)


def _refine(m, skip: int):
    """Index ``k`` of the ``m``-th point (1-based) of a ``skip``-fold refinement that leaves out the
    multiples of ``skip`` (the points a coarse pass checked already)."""
    return m + (m - 1) // (skip - 1)


def check_segments_refined(check_fn: CheckFn, a, b, n, k_max: int, active, skip: int):
    """Second, fine pass over segments a coarse pass of ``n`` intervals found free.

    Checks the points ``a + (k / (skip n)) (b - a)`` for ``k = 1..skip n - 1`` that are not
    multiples of ``skip``, so both passes together check every ``k / (skip n)``.

    Args:
        a, b: (S, 7) segment ends.
        n: (S,) int32 coarse intervals, 1 <= n <= k_max.
        k_max: static upper bound of ``n``.
        active: (S,) bool segments to check.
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
    coll = check_fn(pts.reshape(-1, a.shape[1]), mask.reshape(-1)).reshape(s, ms.shape[0]) & mask
    return coll.any(axis=1)


def check_edges_packed(check_fn: CheckFn, a, b, n, active, capacity: int, skip: int = 0):
    """Check E edges (points ``k = 1..n``) packed densely into calls of ``capacity`` points.

    Each pass takes the unchecked edges in order while their points fit; an edge is always checked
    whole in one pass, so the result of an edge does not depend on the others.

    Args:
        a, b: (E, 7) edge ends.
        n: (E,) int32 intervals per edge, 1 <= n and n * max(1, skip - 1) <= capacity.
        active: (E,) bool edges to check.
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
        coll = check_fn(pts, valid) & valid
        hit = jnp.zeros(e, bool).at[edge].max(coll)
        return todo & ~take, blocked | hit

    _, blocked = jax.lax.while_loop(cond, body, (active & (n > 0), jnp.zeros(e, bool)))
    return blocked


def _n_intervals(length, res, k_max):
    return jnp.clip(jnp.ceil(length / res), 1, k_max).astype(jnp.int32)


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
    return near, q_near, q_near + scale[:, None] * d, _n_intervals(dist * scale, res, k_max), scale


def _rrt_iteration(st: _Slots, cfg: BatchedPlannerConfig, check_fn, lower, upper) -> _Slots:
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
    free1 = check_segments(check_fn, q_near, q_tgt, n1, k_e, running) - 1
    q_new = q_near + (free1 / n1)[:, None] * (q_tgt - q_near)
    new_idx = st.count[b, ta]
    st, added = _add_node(st, ta, q_new, near_a, running & (free1 > 0))

    near_b, q_nb, q_tgt2, n2, scale2 = _steer(
        st.nodes[b, tb], st.count[b, tb], q_new, cfg.connect_max, cfg.resolution, k_c
    )
    first2 = check_segments(check_fn, q_nb, q_tgt2, n2, k_c, added)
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


def _compact(path, length, keep):
    """Keep the waypoints where ``keep`` (P,) holds, in order; pad with the last one."""
    p = jnp.arange(path.shape[0])
    keep = keep & (p < length)
    new_len = jnp.sum(keep)
    order = jnp.argsort(jnp.where(keep, p, path.shape[0] + p))
    out = path[order]
    out = jnp.where((p < new_len)[:, None], out, out[jnp.maximum(new_len - 1, 0)])
    return out, new_len.astype(jnp.int32)


def _dedupe(path, length, eps: float = 1e-6):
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


def _propose_shortcut(
    path, length, key, vertex_mode, cfg: BatchedPlannerConfig, k_sc: int, p_max: int
):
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
    n = _n_intervals(ell, 4 * cfg.shortcut_resolution, k_sc)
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


# ----------------------------------------------------------------------------------------------
# Stages (pure functions of arrays; jitted by BatchedPlanner)


def _straight_stage(check_fn, cfg: BatchedPlannerConfig, starts, goals, valid, force_rrt):
    """Start/goal validity and straight-line check of every query.

    Returns:
        endpoint_bad (N,) bool, line_free (N,) bool.
    """
    nq = starts.shape[0]
    length = jnp.linalg.norm(goals - starts, axis=1)
    # Coarse first (4x the validation spacing), so that a blocked line costs a quarter of its
    # points; the survivors are then checked at the validation spacing and need no second check.
    n_coarse = _n_intervals(length, 4 * cfg.validate_resolution, cfg.check_block // 3)
    a = jnp.concatenate([starts, goals, starts])
    bb = jnp.concatenate([starts, goals, goals])
    n = jnp.concatenate([jnp.ones(nq, jnp.int32), jnp.ones(nq, jnp.int32), n_coarse])
    active = jnp.concatenate([valid, valid, valid & ~force_rrt])
    blocked = check_edges_packed(check_fn, a, bb, n, active, cfg.check_block).reshape(3, nq)
    endpoint_bad = valid & (blocked[0] | blocked[1])
    candidate = valid & ~endpoint_bad & ~blocked[2] & ~force_rrt
    fine_blocked = check_edges_packed(
        check_fn, starts, goals, n_coarse, candidate, cfg.check_block, skip=4
    )
    return endpoint_bad, candidate & ~fine_blocked


def _rrt_stage(
    check_fn,
    cfg: BatchedPlannerConfig,
    lower,
    upper,
    starts,
    goals,
    need,
    key_ids,
    base_key,
):
    """RRT-Connect over the queries where ``need`` holds, with refilled slots.

    Returns:
        paths (N, P, 7), lengths (N,), iterations (N,), solved (N,) bool, indexed like ``starts``.
    """
    nq = starts.shape[0]
    order = jnp.argsort(~need, stable=True).astype(jnp.int32)
    n_rrt = jnp.sum(need).astype(jnp.int32)
    bsz = cfg.batch_size
    cap = cfg.max_iters + 1
    p_max = 2 * cap
    base = jax.random.wrap_key_data(base_key)

    st = _Slots(
        nodes=jnp.zeros((bsz, 2, cap, 7), starts.dtype),
        parent=jnp.zeros((bsz, 2, cap), jnp.int32),
        depth=jnp.zeros((bsz, 2, cap), jnp.int32),
        count=jnp.ones((bsz, 2), jnp.int32),
        key=jnp.zeros((bsz, 2), jnp.uint32),
        it=jnp.zeros(bsz, jnp.int32),
        qid=jnp.full(bsz, -1, jnp.int32),
        status=jnp.full(bsz, EMPTY, jnp.int32),
        conn=jnp.zeros((bsz, 2), jnp.int32),
    )
    out = (
        jnp.zeros((nq, p_max, 7), starts.dtype),
        jnp.zeros(nq, jnp.int32),
        jnp.zeros(nq, jnp.int32),
        jnp.zeros(nq, bool),
    )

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
        return (nxt < n_rrt) | jnp.any(st.status == RUNNING)

    def body(c):
        st, nxt, out = c
        st = jax.lax.fori_loop(
            0, cfg.refill_every, lambda _, s: _rrt_iteration(s, cfg, check_fn, lower, upper), st
        )
        st, out = harvest(st, out)
        st, nxt = refill(st, nxt)
        return st, nxt, out

    st, nxt = refill(st, jnp.int32(0))
    _, _, out = jax.lax.while_loop(cond, body, (st, nxt, out))
    return out


def _shortcut_block(check_fn, cfg: BatchedPlannerConfig, paths, lengths, keys):
    """``shortcut_rounds`` shortcut rounds of a block of paths (M, P, 7) (keys (M, 2) raw)."""
    p_max = paths.shape[1]
    k_sc = int(math.ceil(cfg.shortcut_max / (4 * cfg.shortcut_resolution) - 1e-9))
    paths, lengths = jax.vmap(_dedupe)(paths, lengths)

    def round_(r, c):
        paths, lengths, keys, fails = c
        ks = jax.vmap(lambda k: jax.random.split(jax.random.wrap_key_data(k)))(keys)
        vertex_mode = (r % 2) == 0
        prop = jax.vmap(lambda p, n, k: _propose_shortcut(p, n, k, vertex_mode, cfg, k_sc, p_max))(
            paths, lengths, ks[:, 1]
        )
        # Coarse first (4x the spacing), then the rest of the points of the survivors only.
        live = prop.useful & (fails < cfg.shortcut_patience)
        first = check_segments(check_fn, prop.ca, prop.cb, prop.n, k_sc, live, include_start=True)
        coarse_ok = live & (first > prop.n)
        fine_hit = check_segments_refined(check_fn, prop.ca, prop.cb, prop.n, k_sc, coarse_ok, 4)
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
    return jax.vmap(_dedupe)(paths, lengths)


def _shortcut_stage(
    check_fn,
    cfg: BatchedPlannerConfig,
    width: int,
    starts,
    goals,
    paths,
    lengths,
    line_free,
    need,
    key_ids,
    base_key,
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
    m = min(cfg.shortcut_batch, nq)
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
        p2, l2 = _shortcut_block(check_fn, cfg, paths[rows], ln, kd)
        w = jnp.where(live, rows, nq)
        paths = paths.at[w].set(p2, mode="drop")
        lengths = lengths.at[w].set(l2, mode="drop")
        return blk + 1, paths, lengths

    _, paths, lengths = jax.lax.while_loop(
        lambda c: c[0] < n_blocks, body, (jnp.int32(0), paths, lengths)
    )
    return paths, lengths


def _validate_stage(check_fn, cfg: BatchedPlannerConfig, paths, lengths, ok, line_free):
    """Dense check of every edge of every path in ``ok``; returns (N,) bool, True = valid.

    The free straight lines (``line_free``) were checked at this spacing already and count valid.
    """
    nq, p_max, _ = paths.shape
    a = paths[:, :-1].reshape(-1, 7)
    b = paths[:, 1:].reshape(-1, 7)
    e = jnp.arange(p_max - 1)
    active = (ok[:, None] & (e[None, :] < lengths[:, None] - 1)).reshape(-1)
    n = _n_intervals(jnp.linalg.norm(b - a, axis=1), cfg.validate_resolution, cfg.check_block)
    blocked = check_edges_packed(check_fn, a, b, n, active, cfg.check_block).reshape(nq, p_max - 1)
    return (ok & ~blocked.any(axis=1)) | line_free


# ----------------------------------------------------------------------------------------------
# The shell


def path_lengths_and_costs(paths: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's ``path_len`` and cost of padded paths, vectorized, same formula as ``costs``.

    Args:
        paths: (N, L, 7) float paths in [rad].
        lengths: (N,) waypoints per path; 0 means failed.

    Returns:
        path_len (N,) int64 (0 for failures), cost (N,) float64 (``costs.FAIL_COST`` for failures).
    """
    paths = np.asarray(paths, dtype=np.float64)
    lengths = np.asarray(lengths)
    n = len(lengths)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    seg = np.linalg.norm(np.diff(paths, axis=1), axis=2)
    pieces = np.maximum(1, np.ceil(seg / costs.RESAMPLE_STEP - 1e-9))
    live = np.arange(paths.shape[1] - 1)[None, :] < (lengths[:, None] - 1)
    plen = np.where(lengths >= 2, 1 + np.sum(np.where(live, pieces, 0), axis=1), lengths).astype(
        np.int64
    )
    plen = np.where(lengths > 0, plen, 0)
    cost = np.where(lengths > 0, costs.COST_PER_WAYPOINT * plen, costs.FAIL_COST)
    return plen, cost


def dense_path_valid(checker, path: np.ndarray, resolution: float = 0.01) -> bool:
    """Whether every configuration along ``path`` (at most ``resolution`` [rad] apart) is free.

    A host-side reference check (MuJoCo C through ``checker.is_valid_batch``), independent of the
    batched planner: the path is resampled with :func:`costs.resample_path` and checked whole.
    """
    q = costs.resample_path(np.asarray(path, dtype=np.float64), resolution)
    return bool(np.all(checker.is_valid_batch(q)))


def _bucket(n: int, b: int) -> int:
    blocks = max(1, -(-n // b))
    return b * (1 << (blocks - 1).bit_length())


class BatchedPlanner:
    """Plans many (q_start, q_goal) queries at once; see the module docstring.

    Args:
        check_fn: the batched collision checker, a :class:`CheckFn` (:func:`mujoco_check_fn`,
            :func:`kernel_check_fn`) or a plain jittable ``f(Q, active) -> collides``.
        config: planner settings.
        lower, upper: (7,) joint limits in [rad] for sampling; the Panda's by default.
        device: a ``jax.Device`` to run on (e.g. the host CPU for the MuJoCo C backend on a GPU
            machine); default JAX's default device.
        mesh: a 1-D mesh with axis ``"q"`` (:func:`mjx_reorient.batch.sharding.query_mesh`) to split
            the queries over its devices, ``batch_size`` slots on each; not with ``device``.
            The results equal those of one device.

    The jitted stages are compiled once per queue size bucket (``batch_size * 2**k`` per device);
    the time is reported as ``timing['compile_s']`` of the call that compiled.
    """

    def __init__(
        self,
        check_fn: CheckFn,
        config: BatchedPlannerConfig = BatchedPlannerConfig(),
        lower: np.ndarray = JOINT_LOWER,
        upper: np.ndarray = JOINT_UPPER,
        device=None,
        mesh=None,
    ):
        if device is not None and mesh is not None:
            raise InvalidConfig("BatchedPlanner: give a device or a mesh, not both")
        if mesh is not None and tuple(mesh.axis_names) != (sharding.QUERY_AXIS,):
            raise InvalidConfig(
                f"mesh: expected one axis named {sharding.QUERY_AXIS!r}, got {mesh.axis_names}"
            )
        if not isinstance(check_fn, CheckFn):
            check_fn = CheckFn.from_function(check_fn)
        if not isinstance(config, BatchedPlannerConfig):
            raise InvalidConfig(
                f"config: expected a BatchedPlannerConfig, got {type(config).__name__}"
            )
        self.config = config
        self.check_fn = check_fn
        self.device = device
        self.mesh = mesh
        self.n_shards = 1 if mesh is None else mesh.size
        self._lower64 = np.asarray(lower, dtype=np.float64)
        self._upper64 = np.asarray(upper, dtype=np.float64)
        self.lower = self._lower64.astype(np.float32)
        self.upper = self._upper64.astype(np.float32)
        if self.lower.shape != (7,) or self.upper.shape != (7,) or np.any(self.upper <= self.lower):
            raise InvalidConfig("lower/upper: expected (7,) joint limits with upper > lower")
        cfg = config
        fn = check_fn.fn
        lo, hi = jnp.asarray(self.lower), jnp.asarray(self.upper)

        def bound(params):
            return lambda q, a: fn(params, q, a)

        self._bound = bound
        self._lo, self._hi = lo, hi
        self._fns = {
            "straight": self._jit(
                lambda prm, s, g, v, f: _straight_stage(bound(prm), cfg, s, g, v, f), 5
            ),
            "rrt": self._jit(
                lambda prm, s, g, need, ids, k: _rrt_stage(
                    bound(prm), cfg, lo, hi, s, g, need, ids, k
                ),
                6,
                key_arg=True,
            ),
            "validate": self._jit(
                lambda prm, p, n, ok, lf: _validate_stage(bound(prm), cfg, p, n, ok, lf), 5
            ),
        }
        self._compiled: dict = {}
        self.compile_s = 0.0

    def _jit(self, fn, n_args: int, key_arg: bool = False):
        """Jit a stage ``fn(params, *query_arrays[, key])``; with a mesh it runs per shard."""
        if self.mesh is None:
            return jax.jit(fn)
        rep = (0, n_args - 1) if key_arg else (0,)
        return jax.jit(sharding.per_shard(fn, self.mesh, rep, n_args))

    def _fn(self, name: str):
        if name not in self._fns and name.startswith("shortcut"):
            width = int(name.split(":")[1])
            cfg, bound = self.config, self._bound
            self._fns[name] = self._jit(
                lambda prm, s, g, p, n, lf, need, ids, k: _shortcut_stage(
                    bound(prm), cfg, width, s, g, p, n, lf, need, ids, k
                ),
                9,
                key_arg=True,
            )
        return self._fns[name]

    def _call(self, name: str, *args):
        leaves, treedef = jax.tree_util.tree_flatten(args)
        sig = (
            name,
            treedef,
            tuple((np.shape(x), str(getattr(x, "dtype", type(x)))) for x in leaves),
        )
        fn = self._compiled.get(sig)
        compile_s = 0.0
        if fn is None:
            t0 = time.perf_counter()
            fn = self._fn(name).lower(*args).compile()
            compile_s = time.perf_counter() - t0
            self._compiled[sig] = fn
            self.compile_s += compile_s
        return fn(*args), compile_s

    def plan(
        self,
        q_start: np.ndarray,
        q_goal: np.ndarray,
        seed: int = 0,
        query_ids: np.ndarray | None = None,
        params=None,
    ) -> BatchedPlanResult:
        """Plan every query ``q_start[i] -> q_goal[i]``.

        Args:
            q_start: (N, 7) start configurations in [rad], within the joint limits.
            q_goal: (N, 7) goal configurations in [rad].
            seed: base seed of the planner's PRNG key.
            query_ids: (N,) non-negative ints naming each query's random stream (default 0..N-1);
                the same id, seed and query always give the same result.
            params: the checker's parameters for this call (e.g. another scene's index or kernel
                arrays); default ``check_fn.params``.

        Returns:
            A :class:`BatchedPlanResult` with N rows.

        Raises:
            InvalidConfig: wrong shapes, NaN, configurations outside the joint limits.
        """
        t_all = time.perf_counter()
        qs, qg = self._check_queries(q_start, q_goal)
        n = len(qs)
        ids = np.arange(n, dtype=np.int64) if query_ids is None else np.asarray(query_ids)
        if ids.shape != (n,) or (n and (ids.min() < 0 or ids.max() >= 2**31)):
            raise InvalidConfig(
                f"query_ids: expected {n} integers in [0, 2**31), got shape {ids.shape}"
            )
        key = np.asarray(jax.random.key_data(jax.random.key(int(seed))))
        prm = self.check_fn.params if params is None else params
        timing = dict(
            straight_s=0.0, rrt_s=0.0, shortcut_s=0.0, validate_s=0.0, host_s=0.0, compile_s=0.0
        )

        success = np.zeros(n, bool)
        status = np.full(n, Status.ITERATION_LIMIT, np.int8)
        iterations = np.zeros(n, np.int64)
        paths: list[np.ndarray | None] = [None] * n
        todo = np.arange(n)
        force = np.zeros(n, bool)
        n_replanned = 0
        # Queue rows per device; retries reuse it: no new compilation.
        nq = _bucket(-(-n // self.n_shards), self.config.batch_size)
        for attempt in range(self.config.max_attempts):
            if len(todo) == 0:
                break
            if attempt:
                n_replanned += len(todo)
            k = np.asarray(
                jax.random.key_data(jax.random.fold_in(jax.random.wrap_key_data(key), attempt))
            )
            with contextlib.ExitStack() as stack:
                if self.device is not None:
                    stack.enter_context(jax.default_device(self.device))
                out = self._plan_once(
                    prm, nq, qs[todo], qg[todo], ids[todo], force[todo], k, timing
                )
            ok, st, it, p, ln = out
            iterations[todo] += it
            status[todo] = st
            success[todo] = ok
            for j, i in enumerate(todo):
                if ok[j]:
                    # Back to float64: the exact inputs at the ends, float32 round-off clipped
                    # into the joint limits (the planner checked these paths within 1e-7 rad).
                    path = np.clip(p[j, : ln[j]], self._lower64, self._upper64)
                    path[0], path[-1] = qs[i], qg[i]
                    paths[i] = path
            retry = st == Status.DENSE_CHECK_FAILED
            force[todo[retry]] = True
            todo = todo[retry]

        t0 = time.perf_counter()
        lengths = np.array([0 if p is None else len(p) for p in paths], dtype=np.int64)
        width = max(2, int(lengths.max()) if n else 2)
        out_paths = np.zeros((n, width, 7))
        for i, p in enumerate(paths):
            if p is None:
                out_paths[i] = qs[i]
            else:
                out_paths[i, : len(p)] = p
                out_paths[i, len(p) :] = p[-1]
        plen, cost = path_lengths_and_costs(out_paths, lengths)
        timing["host_s"] += time.perf_counter() - t0
        timing["total_s"] = time.perf_counter() - t_all
        return BatchedPlanResult(
            success=success,
            cost=cost,
            path_len=plen,
            iterations=iterations,
            status=status,
            paths=out_paths,
            lengths=lengths,
            timing=timing,
            n_replanned=n_replanned,
        )

    def _check_queries(self, q_start, q_goal):
        out = []
        for name, q in (("q_start", q_start), ("q_goal", q_goal)):
            try:
                q = np.asarray(q, dtype=np.float64)
            except (TypeError, ValueError):
                raise InvalidConfig(f"{name}: expected an (N, 7) array of joint angles") from None
            if q.ndim != 2 or q.shape[1] != 7:
                raise InvalidConfig(f"{name}: expected shape (N, 7), got {q.shape}")
            if not np.all(np.isfinite(q)):
                raise InvalidConfig(f"{name}: contains NaN or infinite values")
            bad = np.argwhere((q < self._lower64 - 1e-9) | (q > self._upper64 + 1e-9))
            if len(bad):
                i, j = bad[0]
                raise InvalidConfig(
                    f"{name}[{i}]: joint{j + 1} = {q[i, j]:.4f} rad is outside its limits "
                    f"[{self._lower64[j]:.4f}, {self._upper64[j]:.4f}]"
                )
            out.append(q)
        if out[0].shape != out[1].shape:
            raise InvalidConfig(
                f"q_start and q_goal differ in shape: {out[0].shape} vs {out[1].shape}"
            )
        return out

    def _plan_once(self, prm, nq, qs, qg, ids, force, key, timing):
        """One attempt of all four stages on the device(s); host arrays out.

        The queue has ``nq`` rows per device; with D devices, query ``j`` sits in row
        ``j % per`` of device ``j // per`` (``per = ceil(n / D)``), padding after each block.
        """
        n = len(qs)
        per = max(1, -(-n // self.n_shards))
        j = np.arange(n)
        rows = (j // per) * nq + j % per
        total = nq * self.n_shards
        s = np.tile(self.lower, (total, 1))
        g = np.tile(self.lower, (total, 1))
        s[rows], g[rows] = qs, qg
        valid = np.zeros(total, bool)
        valid[rows] = True
        f = np.zeros(total, bool)
        f[rows] = force
        kid = np.zeros(total, np.int32)
        kid[rows] = ids
        if self.mesh is None:
            s, g, valid, f, kid = (jnp.asarray(x) for x in (s, g, valid, f, kid))
            key = jnp.asarray(key)
        else:
            split, whole = sharding.queries_sharding(self.mesh), sharding.replicated(self.mesh)
            s, g, valid, f, kid = jax.device_put((s, g, valid, f, kid), split)
            key, prm = jax.device_put((key, prm), whole)

        def stage(name, label, *args):
            t0 = time.perf_counter()
            out, c = self._call(name, prm, *args)
            jax.block_until_ready(out)
            timing["compile_s"] += c
            timing[label] += time.perf_counter() - t0 - c
            return out

        endpoint_bad, line_free = stage("straight", "straight_s", s, g, valid, f)
        need = valid & ~endpoint_bad & ~line_free
        paths, lengths, iters, solved = stage("rrt", "rrt_s", s, g, need, kid, key)
        t0 = time.perf_counter()
        longest = max(2, int(np.max(np.asarray(lengths))))
        width = max(8, 1 << (longest - 1).bit_length())
        timing["host_s"] += time.perf_counter() - t0
        paths, lengths = stage(
            f"shortcut:{width}", "shortcut_s", s, g, paths, lengths, line_free, solved, kid, key
        )
        valid_path = stage("validate", "validate_s", paths, lengths, solved, line_free)

        t0 = time.perf_counter()
        endpoint_bad, line_free, solved, valid_path, iters, lengths = (
            np.asarray(x)[rows]
            for x in (endpoint_bad, line_free, solved, valid_path, iters, lengths)
        )
        found = line_free | solved
        width = max(2, int(lengths[found].max()) if found.any() else 2)
        paths = np.asarray(paths[:, :width], dtype=np.float64)[rows]
        status = np.where(
            endpoint_bad,
            Status.ENDPOINT_COLLISION,
            np.where(
                ~found,
                Status.ITERATION_LIMIT,
                np.where(valid_path, Status.OK, Status.DENSE_CHECK_FAILED),
            ),
        ).astype(np.int8)
        ok = status == Status.OK
        timing["host_s"] += time.perf_counter() - t0
        return ok, status, np.where(endpoint_bad | line_free, 0, iters), paths, lengths
