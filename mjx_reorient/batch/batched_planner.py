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
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from mjx_reorient.batch import compile_cache, rrt, sharding
from mjx_reorient.batch.backends import (
    CheckFn,
    QueryContext,
    kernel_check_fn,
    make_check_fn,
    mujoco_check_fn,
    resolve_backend,
)
from mjx_reorient.batch.edges import check_edges_packed, check_segments, check_segments_refined
from mjx_reorient.batch.shortcut import shortcut_stage
from mjx_reorient.batch.validation import (
    audit_paths,
    dense_path_valid,
    straight_stage,
    validate_stage,
)
from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion import costs
from mjx_reorient.world.robot import JOINT_LOWER, JOINT_UPPER

compile_cache.enable()

__all__ = [
    "CheckFn",
    "QueryContext",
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
    "audit_paths",
    "path_lengths_and_costs",
]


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
    compact_min: int = 64
    """Smallest slot batch of the compacted RRT tail: once the queue is empty the running slots
    move into ``batch_size / 4**k`` slots, not below this; 0 switches compaction off."""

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
        if not isinstance(self.compact_min, (int, np.integer)) or self.compact_min < 0:
            raise InvalidConfig(
                f"BatchedPlannerConfig.compact_min must be an integer >= 0, got {self.compact_min!r}"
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
        self._lo, self._hi = jnp.asarray(self.lower), jnp.asarray(self.upper)
        self._sizes = rrt.slot_sizes(config.batch_size, config.compact_min)
        self._fns: dict = {}
        self._compiled: dict = {}
        self.compile_s = 0.0
        self.last_slot_batches: list[int] = []
        """Slot batches the last attempt's RRT phases ran with (the compaction schedule)."""

    def _bound(self, prm, ctx, carry: bool):
        fn = self.check_fn.fn
        return lambda q, a, rows: fn(prm, q, a, ctx, rows, carry)

    def _jit(self, fn, n_args: int, replicated=()):
        """Jit a stage; with a mesh it runs per shard (``replicated`` args whole on each)."""
        if self.mesh is None:
            return jax.jit(fn)
        return jax.jit(sharding.per_shard(fn, self.mesh, tuple(replicated), n_args))

    def _fn(self, name: str):
        """The jitted stage ``name`` (``kind:static:...``), built on first use."""
        if name in self._fns:
            return self._fns[name]
        cfg, lo, hi = self.config, self._lo, self._hi
        kind, *st = name.split(":")
        carry = st[-1] == "1" if st else False
        b = self._bound
        if kind == "straight":
            f = self._jit(
                lambda prm, c, s, g, v, fr: straight_stage(b(prm, c, carry), cfg, s, g, v, fr),
                6,
                (0,),
            )
        elif kind == "rrt_init":
            batch = int(st[0])
            f = self._jit(lambda s, need: rrt.rrt_init(cfg, s, need, batch), 2)
        elif kind == "rrt":
            low = int(st[0])

            def phase(prm, c, s, g, ids, state, k):
                out = rrt.rrt_phase(b(prm, c, carry), cfg, lo, hi, s, g, ids, k, state, low)
                return out, out.n_running()

            f = self._jit(phase, 7, (0, 6))
        elif kind == "shrink":
            batch = int(st[0])
            f = self._jit(lambda state: rrt.rrt_shrink(state, batch), 1)
        elif kind == "shortcut":
            width, block = int(st[0]), int(st[1])
            f = self._jit(
                lambda prm, c, s, g, p, n, lf, need, ids, k: shortcut_stage(
                    b(prm, c, carry), cfg, width, s, g, p, n, lf, need, ids, k, block
                ),
                10,
                (0, 9),
            )
        elif kind == "validate":
            f = self._jit(
                lambda prm, c, p, n, ok, lf: validate_stage(b(prm, c, carry), cfg, p, n, ok, lf),
                6,
                (0,),
            )
        else:  # pragma: no cover - internal names only
            raise KeyError(name)
        self._fns[name] = f
        return f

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
            A :class:`BatchedPlanResult` with N rows.

        Raises:
            InvalidConfig: wrong shapes, NaN, configurations outside the joint limits, a bad
                context (negative scene ids, a carrying query without a finite ``attach_T``).
        """
        t_all = time.perf_counter()
        qs, qg = self._check_queries(q_start, q_goal)
        n = len(qs)
        ids = np.arange(n, dtype=np.int64) if query_ids is None else np.asarray(query_ids)
        if ids.shape != (n,) or (n and (ids.min() < 0 or ids.max() >= 2**31)):
            raise InvalidConfig(
                f"query_ids: expected {n} integers in [0, 2**31), got shape {ids.shape}"
            )
        ctx = self._context(n, scene_id, attach_T, carrying, object_id, finger)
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

    def _context(self, n, scene_id, attach_T, carrying, object_id, finger) -> QueryContext:
        """The queries' :class:`QueryContext` (host arrays), validated."""

        def ints(x, name, default):
            if x is None:
                return default.copy()
            try:
                v = np.asarray(x)
            except (TypeError, ValueError):
                raise InvalidConfig(f"{name}: expected {n} integers") from None
            if v.shape != (n,) or not np.issubdtype(v.dtype, np.integer) or (n and v.min() < 0):
                raise InvalidConfig(
                    f"{name}: expected {n} non-negative integers, got shape {v.shape} of {v.dtype}"
                )
            return v.astype(np.int32)

        sid = ints(scene_id, "scene_id", np.zeros(n, np.int32))
        oid = ints(object_id, "object_id", sid)
        carry = np.zeros(n, bool) if carrying is None else np.asarray(carrying)
        if carry.shape != (n,) or carry.dtype != bool:
            raise InvalidConfig(f"carrying: expected {n} booleans, got shape {carry.shape}")
        att = np.tile(np.eye(4, dtype=np.float32), (n, 1, 1))
        if attach_T is not None:
            a = np.asarray(attach_T, dtype=np.float64)
            if a.shape != (n, 4, 4):
                raise InvalidConfig(f"attach_T: expected shape ({n}, 4, 4), got {a.shape}")
            att[carry] = a[carry]
        elif carry.any():
            raise InvalidConfig("attach_T: required when some query has carrying=True")
        if not np.all(np.isfinite(att)):
            raise InvalidConfig("attach_T: contains NaN or infinite values")
        f = self.check_fn.finger if finger is None else finger
        fing = np.broadcast_to(np.asarray(f, dtype=np.float32), (n,)).copy()
        if not np.all(np.isfinite(fing)) or np.any(fing < 0):
            raise InvalidConfig("finger: expected finite openings >= 0 m")
        return QueryContext(sid, oid, carry, att, fing)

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

    def _plan_once(self, prm, nq, qs, qg, ids, force, ctx, key, timing):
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
        full = QueryContext.default(total, self.check_fn.finger)
        for x, v in zip(full, ctx, strict=True):
            x[rows] = v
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
            out, comp = self._call(name, *args)
            jax.block_until_ready(out)
            timing["compile_s"] += comp
            timing[label] += time.perf_counter() - t0 - comp
            return out

        endpoint_bad, line_free = stage(f"straight:{carry}", "straight_s", prm, c, s, g, valid, f)
        need = valid & ~endpoint_bad & ~line_free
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
        width = max(8, 1 << (longest - 1).bit_length())
        # Shortcut blocks as large as the solved paths of the busiest device need (a power of
        # two of at least 64, at most shortcut_batch): a round costs what its rows cost.
        n_sc = int(np.asarray(solved).reshape(self.n_shards, -1).sum(axis=1).max())
        block = min(self.config.shortcut_batch, max(64, 1 << max(n_sc - 1, 0).bit_length()))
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
