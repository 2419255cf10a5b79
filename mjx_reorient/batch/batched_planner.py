"""A vectorized RRT-Connect that solves many joint-space planning queries at once (PCE labels).

Contract (what the label pipeline calls)::

    planner = BatchedPlanner(make_check_fn([scene_0, ..., scene_k], "gpu"), BatchedPlannerConfig())
    res = planner.plan(q_start (N, 7), q_goal (N, 7), seed=0, query_ids=(N,),
                       scene_id=(N,), attach_T=(N, 4, 4), carrying=(N,), object_id=(N,),
                       finger=(N,))
    res.success (N,) bool, res.cost (N,) (0.1 * path_len, 20 on failure), res.path_len (N,),
    res.paths (N, L, 7) padded by the last waypoint, res.lengths (N,), res.status (N,)

* ``scene_id``: the scene of each query (the checker's list: one ``CollisionChecker`` per scene
  on the CPU, one stacked kernel on the GPU); all scenes of a run share one batch and one
  compiled planner.
* ``carrying``: the object moves with the tcp at ``attach_T`` (tcp -> object, [m]); False: the
  hand is empty and the object rests where its scene has it. ``object_id`` picks the carried
  geometry on the GPU (default: the scene's own object; the CPU carries the scene's own).
* ``finger``: opening of each finger joint [m] (default the backend's, fingers open).
* Every returned path passed the dense re-check on the device at ``validate_resolution`` with the
  planner's own checker and padding; :func:`~mjx_reorient.batch.validation.audit_paths` has
  MuJoCo C audit a sample of them.
* A query's result depends only on the seed, its id, its start/goal and its context, not on the
  batch, the other queries, the compaction or the number of devices (up to float32 round-off of
  the waypoints where the batch shape changes, see :mod:`~mjx_reorient.batch.rrt`).

Every collision check goes through one batched :class:`~mjx_reorient.batch.backends.CheckFn`
(:mod:`~mjx_reorient.batch.backends`). A call runs these jitted stages on the device(s):

1. *Straight lines* (:func:`~mjx_reorient.batch.validation.straight_stage`): start, goal and the
   straight segment of every query; a query whose start or goal collides fails at once, one
   whose line is free is solved with the 2-waypoint path.
2. *RRT-Connect* (:mod:`~mjx_reorient.batch.rrt`) over ``batch_size`` refilled slots, then, once
   the queue is empty, over compacted power-of-two batches down to ``compact_min`` slots.
3. *Shortcutting* (:mod:`~mjx_reorient.batch.shortcut`).
4. *Validation* (:func:`~mjx_reorient.batch.validation.validate_stage`): a query whose path fails
   is planned again with a fresh key (RRT only, at most ``max_attempts`` times) and otherwise
   reported failed; it is never returned as valid.

With a ``mesh`` (``sharding.query_mesh``) the queue is split over the mesh's devices and every
stage runs per device under ``shard_map``, with ``batch_size`` slots on each device; the results
equal those of one device. Costs are the paper's (:mod:`mjx_reorient.motion.costs`), computed on
the host in float64 from the returned paths. JAX's persistent compilation cache is switched on
when this module is imported (:mod:`~mjx_reorient.batch.compile_cache`).

This module is the shell that runs the stages (the attempts, the slot-refill and compaction
schedule); the settings and the result are :mod:`~mjx_reorient.batch.planner_config`, the jitted
stages :mod:`~mjx_reorient.batch.planner_stages`, the host-side checks, queue layout and padded
outputs :mod:`~mjx_reorient.batch.planner_host`.
"""

from __future__ import annotations

import contextlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_reorient.batch import compile_cache, planner_host, rrt, sharding
from mjx_reorient.batch.backends import CheckFn, QueryContext
from mjx_reorient.batch.planner_config import (
    BatchedPlannerConfig,
    BatchedPlanResult,
    Status,
    path_lengths_and_costs,
)
from mjx_reorient.batch.planner_stages import PlannerStages
from mjx_reorient.errors import InvalidConfig
from mjx_reorient.world.robot import JOINT_LOWER, JOINT_UPPER

compile_cache.enable()

__all__ = ["BatchedPlanner"]


class BatchedPlanner:
    """Plans many (q_start, q_goal) queries at once; see the module docstring.

    Args:
        check_fn: the batched collision checker, a :class:`~mjx_reorient.batch.backends.CheckFn`
            (``backends.mujoco_check_fn``, ``backends.kernel_check_fn``) or a plain jittable
            ``f(Q, active) -> collides``.
        config: planner settings.
        lower, upper: (7,) joint limits in [rad] for sampling; the Panda's by default.
        device: a ``jax.Device`` to run on (e.g. the host CPU for the MuJoCo C backend on a GPU
            machine); default JAX's default device.
        mesh: a 1-D mesh with axis ``"q"`` (:func:`mjx_reorient.batch.sharding.query_mesh`) to split
            the queries over its devices, ``batch_size`` slots on each; not with ``device``.
            The results equal those of one device.
        reuse_shapes: give every call the largest queue, shortcut width and shortcut block of
            the calls before (all powers of two), so that calls of a long run (the labeller's
            chunks) stop compiling new stage signatures once the largest have been seen; the
            extra rows are inactive. A query's result is the same either way up to float32
            round-off where a shape changes (see the module docstring).

    The jitted stages are compiled once per queue size bucket (``batch_size * 2**k`` per device);
    the time is reported as ``timing['compile_s']`` of the call that compiled.
    """

    def __init__(
        self,
        check_fn: CheckFn,
        config: BatchedPlannerConfig = BatchedPlannerConfig(),  # noqa: B008 (frozen)
        lower: np.ndarray = JOINT_LOWER,
        upper: np.ndarray = JOINT_UPPER,
        device=None,
        mesh=None,
        reuse_shapes: bool = False,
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
        self._stages = PlannerStages(check_fn, config, self.lower, self.upper, mesh)
        self._sizes = rrt.slot_sizes(config.batch_size, config.compact_min)
        self.reuse_shapes = bool(reuse_shapes)
        self._largest = dict(nq=0, width=0, block=0)
        self.last_slot_batches: list[int] = []
        """Slot batches the last attempt's RRT phases ran with (the compaction schedule)."""

    def _reuse(self, name: str, size: int) -> int:
        """``size``, or with ``reuse_shapes`` the largest of its kind this planner used so far."""
        if not self.reuse_shapes:
            return size
        self._largest[name] = max(self._largest[name], size)
        return self._largest[name]

    @property
    def compile_s(self) -> float:
        """Seconds spent compiling the stages, over the planner's life."""
        return self._stages.compile_s

    def plan(
        self,
        q_start: np.ndarray,
        q_goal: np.ndarray,
        seed: int = 0,
        query_ids: np.ndarray | None = None,
        params=None,
        scene_id: np.ndarray | None = None,
        attach_T: np.ndarray | None = None,
        carrying: np.ndarray | None = None,
        object_id: np.ndarray | None = None,
        finger: np.ndarray | float | None = None,
    ) -> BatchedPlanResult:
        """Plan every query ``q_start[i] -> q_goal[i]``.

        Args:
            q_start: (N, 7) start configurations in [rad], within the joint limits.
            q_goal: (N, 7) goal configurations in [rad].
            seed: base seed of the planner's PRNG key.
            query_ids: (N,) non-negative ints naming each query's random stream (default 0..N-1);
                the same id, seed, query and context always give the same result.
            params: the checker's parameters for this call (e.g. another scene's kernel arrays);
                default ``check_fn.params``.
            scene_id: (N,) int scene of each query (default 0): a checker of the CPU backend,
                a scene of a stacked kernel (``make_check_fn(list_of_scenes)``).
            attach_T: (N, 4, 4) pose of the carried object in the tcp frame [m] (rows where
                ``carrying`` is False are ignored); required when any query carries.
            carrying: (N,) bool, the query moves the object (default all False: empty hand).
            object_id: (N,) int geometry of the carried / resting object (GPU kernel's object
                table; default ``scene_id``).
            finger: (N,) or scalar opening of each finger joint [m] (default the backend's).

        Returns:
            A :class:`~mjx_reorient.batch.planner_config.BatchedPlanResult` with N rows.

        Raises:
            InvalidConfig: wrong shapes, NaN, configurations outside the joint limits, a bad
                context (negative scene ids, a carrying query without a finite ``attach_T``).
        """
        t_all = time.perf_counter()
        qs, qg = planner_host.check_queries(q_start, q_goal, self._lower64, self._upper64)
        n = len(qs)
        ids = planner_host.check_query_ids(query_ids, n)
        ctx = planner_host.query_context(
            n, scene_id, attach_T, carrying, object_id, finger, self.check_fn.finger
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
        nq = self._reuse(
            "nq", planner_host.queue_size(-(-n // self.n_shards), self.config.batch_size)
        )
        for attempt in range(self.config.max_attempts):
            if len(todo) == 0:
                break
            if attempt:
                n_replanned += len(todo)
            k = np.asarray(
                jax.random.key_data(jax.random.fold_in(jax.random.wrap_key_data(key), attempt))
            )
            sub = QueryContext(*(x[todo] for x in ctx))
            with contextlib.ExitStack() as stack:
                if self.device is not None:
                    stack.enter_context(jax.default_device(self.device))
                out = self._plan_once(
                    prm, nq, qs[todo], qg[todo], ids[todo], force[todo], sub, k, timing
                )
            ok, st, it, p, ln = out
            iterations[todo] += it
            status[todo] = st
            success[todo] = ok
            for j, i in enumerate(todo):
                if ok[j]:
                    paths[i] = planner_host.float64_path(
                        p[j, : ln[j]], qs[i], qg[i], self._lower64, self._upper64
                    )
            retry = st == Status.DENSE_CHECK_FAILED
            force[todo[retry]] = True
            todo = todo[retry]

        t0 = time.perf_counter()
        out_paths, lengths = planner_host.padded_paths(paths, qs)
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

    def _plan_once(self, prm, nq, qs, qg, ids, force, ctx, key, timing):
        """One attempt of all four stages on the device(s); host arrays out
        (:func:`~mjx_reorient.batch.planner_host.unpack_attempt`).

        The queue has ``nq`` rows per device (:func:`~mjx_reorient.batch.planner_host.queue_rows`).
        """
        rows = planner_host.queue_rows(len(qs), nq, self.n_shards)
        s, g, valid, f, kid, full = planner_host.pack_queue(
            rows, nq * self.n_shards, qs, qg, ids, force, ctx, self.lower, self.check_fn.finger
        )
        carry = "1" if bool(np.any(ctx.carrying)) else "0"
        if self.mesh is None:
            s, g, valid, f, kid = (jnp.asarray(x) for x in (s, g, valid, f, kid))
            c = QueryContext(*(jnp.asarray(x) for x in full))
            key = jnp.asarray(key)
        else:
            split, whole = sharding.queries_sharding(self.mesh), sharding.replicated(self.mesh)
            s, g, valid, f, kid, c = jax.device_put((s, g, valid, f, kid, full), split)
            c = QueryContext(*c)
            key, prm = jax.device_put((key, prm), whole)

        def stage(name, label, *args):
            t0 = time.perf_counter()
            out, comp = self._stages.call(name, *args)
            jax.block_until_ready(out)
            timing["compile_s"] += comp
            timing[label] += time.perf_counter() - t0 - comp
            return out

        endpoint_bad, line_free = stage(f"straight:{carry}", "straight_s", prm, c, s, g, valid, f)
        need = valid & ~endpoint_bad & ~line_free
        # RRT-Connect: refilled slots while the queue lasts, then compacted into smaller batches.
        sizes = self._sizes
        state = stage(f"rrt_init:{sizes[0]}", "rrt_s", s, need)
        b = sizes[0]
        self.last_slot_batches = []
        while True:
            smaller = [z for z in sizes if z < b]
            low = max(smaller) if smaller else 0
            self.last_slot_batches.append(b)
            state, running = stage(f"rrt:{low}:{carry}", "rrt_s", prm, c, s, g, kid, state, key)
            if low == 0:
                break
            n_run = int(np.max(np.asarray(running)))
            if n_run == 0:
                break
            b = min(z for z in sizes if z >= n_run)
            state = stage(f"shrink:{b}", "rrt_s", state)
        paths, lengths, iters, solved = state.paths, state.lengths, state.iters, state.solved
        t0 = time.perf_counter()
        longest = max(2, int(np.max(np.asarray(lengths))))
        width = self._reuse("width", max(8, 1 << (longest - 1).bit_length()))
        # Shortcut blocks as large as the solved paths of the busiest device need (a power of
        # two of at least 64, at most shortcut_batch): a round costs what its rows cost.
        n_sc = int(np.asarray(solved).reshape(self.n_shards, -1).sum(axis=1).max())
        block = min(self.config.shortcut_batch, max(64, 1 << max(n_sc - 1, 0).bit_length()))
        block = self._reuse("block", block)
        timing["host_s"] += time.perf_counter() - t0
        paths, lengths = stage(
            f"shortcut:{width}:{block}:{carry}",
            "shortcut_s",
            prm,
            c,
            s,
            g,
            paths,
            lengths,
            line_free,
            solved,
            kid,
            key,
        )
        valid_path = stage(
            f"validate:{carry}", "validate_s", prm, c, paths, lengths, solved, line_free
        )

        t0 = time.perf_counter()
        out = planner_host.unpack_attempt(
            rows, endpoint_bad, line_free, solved, valid_path, iters, lengths, paths
        )
        timing["host_s"] += time.perf_counter() - t0
        return out
