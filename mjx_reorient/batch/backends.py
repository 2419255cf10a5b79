"""The batched planner's collision-check backends: one batched function, two implementations.

Every check of the planner goes through ``check_fn(params, Q, active, ctx, rows, carry)``:
``Q`` (N, 7) arm configurations in [rad], ``active`` (N,) bool (False rows are padding and come
back False), ``rows`` (N,) int32 the query (a row of the per-query table ``ctx``, a
:class:`QueryContext`) each configuration belongs to, and ``carry`` a static bool: False when no
query of the call carries an object (the cheaper kernel is compiled). Result (N,) bool, True =
in collision.

* :func:`mujoco_check_fn` (CPU): MuJoCo C through a host callback into
  ``CollisionChecker.is_valid_batch``; only the active rows are checked, grouped by scene, finger
  opening and carried object (``set_attached`` / ``release`` around each group).
* :func:`kernel_check_fn` (GPU): a jittable per-configuration kernel
  (``collision_mjx.check_config``) vmapped over the active rows, gathered into chunks, once for
  the empty-hand rows and once for the carrying ones.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental.buffer_callback import buffer_callback

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.world.robot import FINGER_MAX, JOINT_LOWER, JOINT_UPPER

__all__ = [
    "QueryContext",
    "CheckFn",
    "mujoco_check_fn",
    "kernel_check_fn",
    "resolve_backend",
    "make_check_fn",
]


class QueryContext(NamedTuple):
    """What a query's collision checks depend on besides the configuration (one row per query).

    Every field has the query axis first (M queries).
    """

    scene: Any
    """(M,) int32 scene index (a checker on the CPU backend, a stacked kernel's scene on the GPU)."""
    obj: Any
    """(M,) int32 object geometry index (the kernel's object table: scene ``k``'s object is
    object ``k``); the CPU backend carries the scene's own object and ignores it."""
    carrying: Any
    """(M,) bool: the object moves with the tcp at ``attach_T`` (else the hand is empty and the
    object rests where its scene has it)."""
    attach_T: Any
    """(M, 4, 4) float32 pose of the carried object in the tcp frame [m] (ignored when not
    carrying)."""
    finger: Any
    """(M,) float32 opening of each finger joint [m] (half the gap between the pads)."""

    @staticmethod
    def default(m: int, finger: float = FINGER_MAX) -> QueryContext:
        """M queries in scene 0 with the hand empty and the fingers at ``finger`` [m]."""
        return QueryContext(
            scene=np.zeros(m, np.int32),
            obj=np.zeros(m, np.int32),
            carrying=np.zeros(m, bool),
            attach_T=np.tile(np.eye(4, dtype=np.float32), (m, 1, 1)),
            finger=np.full(m, finger, np.float32),
        )


class CheckFn(NamedTuple):
    """The one batched collision checker: ``fn(params, Q, active, ctx, rows, carry) -> collides``.

    See the module docstring for the arguments. ``params`` is a pytree handed to the jitted
    planner as an argument, so other scenes of the same shapes reuse the compiled planner.
    """

    fn: Callable
    """``fn(params, Q, active, ctx, rows, carry) -> (N,) bool``; jittable, ``carry`` static."""
    params: Any
    """Pytree of arrays passed to ``fn``."""
    backend: str = "custom"
    """``"cpu"`` (MuJoCo C), ``"gpu"`` (sphere kernel) or ``"custom"``."""
    finger: float = FINGER_MAX
    """Default finger opening [m] of queries that give none."""
    key: str | None = None
    """What ``fn`` computes besides its arguments' shapes (its code and settings), for the
    on-disk stage cache (:mod:`~mjx_reorient.batch.stage_cache`); None: never stored."""

    def __call__(self, q, active, ctx=None, rows=None, carry: bool = False):
        if ctx is None:
            ctx = jax.tree.map(jnp.asarray, QueryContext.default(1, self.finger))
            rows = jnp.zeros(q.shape[0], jnp.int32)
        return self.fn(self.params, q, active, ctx, rows, carry)

    @staticmethod
    def from_function(f: Callable) -> CheckFn:
        """Wrap a jittable ``f(Q, active) -> collides`` that needs no context or parameters."""
        return CheckFn(lambda _p, q, a, _c, _r, _carry: f(q, a), jnp.zeros((), jnp.int32))


def mujoco_check_fn(
    checkers, lower=JOINT_LOWER, upper=JOINT_UPPER, finger: float = FINGER_MAX
) -> CheckFn:
    """The CPU backend: MuJoCo C through a host callback.

    Args:
        checkers: one :class:`~mjx_reorient.motion.collision.CollisionChecker` or a list of them
            (scene ``k`` of a query is ``checkers[k]``); plain objects with ``is_valid_batch(Q (M,
            7) float64) -> (M,) bool`` (True = free) work for empty-hand queries.
        lower, upper: (7,) joint limits in [rad]; the float32 configurations are clipped into them
            (float32 round-off can put a configuration at a limit 1e-7 rad outside it).
        finger: default opening of each finger [m].

    On CPU devices the call is a ``buffer_callback`` that hands MuJoCo XLA's own host buffers;
    ``jax.pure_callback`` (used on other platforms) first copies its arguments onto CPU device 0,
    and with several CPU devices (a sharded planner) that copy can wait forever behind device 0's
    own computation. The callbacks of a sharded planner's devices run concurrently on host
    threads, while a checker owns one ``MjData``, so calls into a checker are serialized by a
    lock; a checker's state (finger opening, held object) is restored after each call.
    """
    checkers = list(checkers) if isinstance(checkers, (list, tuple)) else [checkers]
    locks = [threading.Lock() for _ in checkers]
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)

    def check_group(ck, q, fing, carrying, attach):
        if not hasattr(ck, "set_attached"):
            return np.asarray(ck.is_valid_batch(q), dtype=bool)
        w0 = ck.finger_opening
        try:
            if carrying:
                ck.set_attached(attach.astype(np.float64), 2.0 * fing)
            else:
                ck.set_finger_opening(2.0 * fing)
            return np.asarray(ck.is_valid_batch(q), dtype=bool)
        finally:
            ck.release(finger_opening=w0)

    def host(q, active, scene, carrying, attach, fing, rows):
        q = np.asarray(q)
        active = np.asarray(active, dtype=bool)
        out = np.zeros(len(q), dtype=bool)
        idx = np.flatnonzero(active)
        if not len(idx):
            return out
        r = np.asarray(rows)[idx]
        scene, carrying = np.asarray(scene), np.asarray(carrying, bool)
        attach, fing = np.asarray(attach, np.float32), np.asarray(fing, np.float32)
        # Group the queries by everything a checker's state depends on.
        keys = np.concatenate(
            [
                scene[:, None].astype(np.float32),
                fing[:, None],
                carrying[:, None].astype(np.float32),
                np.where(carrying[:, None], attach.reshape(-1, 16), 0.0),
            ],
            axis=1,
        )
        _, group_of_query = np.unique(keys, axis=0, return_inverse=True)
        group = group_of_query.reshape(-1)[r]
        for gid in np.unique(group):
            sel = idx[group == gid]
            i = int(r[group == gid][0])
            k = int(scene[i])
            if not 0 <= k < len(checkers):
                raise InvalidConfig(f"scene {k}: the CPU backend has {len(checkers)} checkers")
            qa = np.clip(q[sel].astype(np.float64), lo, hi)
            with locks[k]:
                valid = check_group(checkers[k], qa, float(fing[i]), carrying[i], attach[i])
            out[sel] = ~valid
        return out

    def host_into(_ctx, out, *args):
        np.asarray(out)[...] = host(*(np.asarray(a) for a in args))

    def fn(_params, q, active, ctx, rows, carry):
        shape = jax.ShapeDtypeStruct((q.shape[0],), jnp.bool_)
        args = (q, active, ctx.scene, ctx.carrying, ctx.attach_T, ctx.finger, rows)
        on_cpu = buffer_callback(host_into, shape, vmap_method="sequential")

        def elsewhere(*a):
            return jax.pure_callback(host, shape, *a, vmap_method="sequential")

        return jax.lax.platform_dependent(*args, cpu=on_cpu, default=elsewhere)

    return CheckFn(fn, jnp.zeros((), jnp.int32), "cpu", finger)


def kernel_check_fn(
    check_config,
    params,
    finger: float = FINGER_MAX,
    chunk: int = 16384,
    compact: bool = True,
    stacked: bool | None = None,
    split: tuple | None = None,
) -> CheckFn:
    """The GPU backend: a jittable per-configuration kernel vmapped over the rows.

    With ``compact`` the active rows are gathered to the front and only ``ceil(n_active / chunk)``
    chunks of ``chunk`` rows are evaluated (a loop with a data-dependent trip count), so the cost
    follows the real work: padding rows, finished query slots and points beyond a short edge cost
    nothing, as they do on the CPU backend. A call that may carry (``carry``) runs its empty-hand
    and carrying rows through one loop (empty-hand rows first), the carried object's terms
    against the obstacles only in the chunks that hold a carrying row (see ``split``).

    Args:
        check_config: ``check_config(params, q (7,), finger, attach_T or None[, scene=, obj=])
            -> (collides, signed_distance)`` (``mjx_reorient.batch.collision_mjx.check_config``).
        params: the kernel's parameter pytree: one scene's (``make_sphere_kernel``) or a stack
            of scenes (``collision_mjx.stack_kernels``).
        finger: default opening of each finger [m].
        chunk: rows evaluated per kernel call (bounds memory).
        compact: skip inactive rows (else every row is evaluated, in ``lax.map`` chunks).
        stacked: whether ``params`` is a stack (then ``scene=``/``obj=`` are passed); default:
            detected from a ``SphereModel``'s shapes (False for other pytrees).
        split: ``(check_robot, held_distance)`` of ``check_config`` (found by itself for
            ``collision_mjx.check_config``): a call that may carry then runs every row through
            one program, the carried object's terms only in chunks where some row carries
            (else two loops, one per kind: each a copy of the kernel in the compiled stage).
    """
    from mjx_reorient.batch import collision_mjx

    if split is None and check_config is collision_mjx.check_config:
        split = (collision_mjx.check_robot, collision_mjx.held_distance)
    far = collision_mjx.FAR
    if split is not None:
        check_robot, held_distance = split
    if stacked is None:
        from mjx_reorient.batch.kernel_model import SphereModel, n_scenes

        stacked = isinstance(params, SphereModel) and n_scenes(params) is not None

    def kw_of(c):
        return {"scene": c.scene, "obj": c.obj} if stacked else {}

    def one(p, carrying):
        def f(x, c):
            return check_config(p, x, c.finger, c.attach_T if carrying else None, **kw_of(c))[0]

        return jax.vmap(f)

    def mixed(p, x, c, held, live):
        """Rows that carry or not, through one program: the carried object's own terms run
        only when some live row of the chunk carries (a ``cond`` outside the ``vmap``)."""
        sd, T = jax.vmap(
            lambda x1, c1, h: check_robot(p, x1, c1.finger, c1.attach_T, h, **kw_of(c1))
        )(x, c, held)
        hh = held & live
        dh = jax.lax.cond(
            jnp.any(hh),
            lambda: jax.vmap(lambda T1, c1: held_distance(p, T1, **kw_of(c1)))(T, c),
            lambda: jnp.full(sd.shape, far, sd.dtype),
        )
        return jnp.minimum(sd, jnp.where(hh, dh, far)) < 0.0

    def run(p, q, sel, ctx, rows, carrying, held=None):
        """``carrying``: False (empty hand), True (every row carries) or "mixed" (``held``)."""
        n = q.shape[0]
        c = min(chunk, n)
        nb = -(-n // c)
        f = None if carrying == "mixed" else one(p, carrying)
        if f is None and split is None:
            # A checker without the split: both kinds through their own loops, as before.
            return run(p, q, sel & ~held, ctx, rows, False) | run(p, q, sel & held, ctx, rows, True)

        def ctx_of(r):
            return jax.tree.map(lambda x: x[r], ctx)

        def chunk_of(ii, start):
            live = start + jnp.arange(c) < n_live
            if f is None:
                return mixed(p, q[ii], ctx_of(rows[ii]), held[ii], live)
            return f(q[ii], ctx_of(rows[ii]))

        if not compact:
            n_live = n
            pad = nb * c - n
            ids = jnp.concatenate([jnp.arange(n), jnp.zeros(pad, jnp.int32)]) if pad else None
            ids = jnp.arange(n) if ids is None else ids
            out = jax.lax.map(
                lambda a: chunk_of(a[0], a[1]), (ids.reshape(nb, c), jnp.arange(nb) * c)
            )
            return out.reshape(-1)[:n] & sel
        if f is None:
            # Empty-hand rows first, then carrying ones: at most one chunk mixes the two.
            order = jnp.where(sel, held.astype(jnp.int32), 2)
            idx = jnp.argsort(order, stable=True)
            if nb * c > n:
                idx = jnp.concatenate([idx, jnp.zeros(nb * c - n, idx.dtype)])
        else:
            idx = jnp.nonzero(sel, size=nb * c, fill_value=0)[0]
        n_live = jnp.sum(sel)

        def body(i, out):
            ii = jax.lax.dynamic_slice_in_dim(idx, i * c, c)
            return jax.lax.dynamic_update_slice_in_dim(out, chunk_of(ii, i * c), i * c, 0)

        out = jax.lax.fori_loop(0, (n_live + c - 1) // c, body, jnp.zeros(nb * c, bool))
        live = jnp.arange(nb * c) < n_live
        res = jnp.zeros(n, bool).at[jnp.where(live, idx, n)].set(out, mode="drop")
        return res & sel

    def fn(p, q, active, ctx, rows, carry):
        if not carry:
            return run(p, q, active, ctx, rows, False)
        return run(p, q, active, ctx, rows, "mixed", ctx.carrying[rows])

    key = None
    if check_config is collision_mjx.check_config:
        key = f"sphere-kernel:chunk={chunk}:compact={compact}:stacked={stacked}:split={split is not None}"
    # One jitted checker: every call site of a stage with the same shapes lowers to one function.
    return CheckFn(jax.jit(fn, static_argnums=5), params, "gpu", finger, key)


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
    scenes,
    backend: str = "auto",
    padding: float | None = None,
    finger: float = FINGER_MAX,
) -> CheckFn:
    """Build the collision backend for one scene or a list of scenes (query ``scene`` indices).

    Args:
        scenes: a :class:`~mjx_reorient.world.scene.Scene` or a list of them; each object rests
            where its ``scene.data`` has it and counts as an obstacle unless carried.
        backend: ``"cpu"``, ``"gpu"`` or ``"auto"`` (:func:`resolve_backend`).
        padding: safety padding in [m]; default: each backend's own default.
        finger: default opening of each finger in [m], fingers open by default.

    With several scenes the GPU kernels are built with one padded size
    (``KernelSizes.covering``) and stacked (``stack_kernels``): one compiled planner serves them.

    Raises:
        InvalidConfig: an unknown backend name.
    """
    backend = resolve_backend(backend)
    many = isinstance(scenes, (list, tuple))
    scenes = list(scenes) if many else [scenes]
    if backend == "cpu":
        from mjx_reorient.motion import collision

        pad = collision.DEFAULT_PADDING if padding is None else padding
        return mujoco_check_fn(
            [collision.CollisionChecker(s, padding=pad, finger_opening=2 * finger) for s in scenes],
            finger=finger,
        )
    from mjx_reorient.batch.collision_mjx import check_config
    from mjx_reorient.batch.kernel_build import make_sphere_kernel, make_sphere_kernels
    from mjx_reorient.batch.kernel_model import stack_kernels

    kw = {} if padding is None else {"padding": padding}
    if not many:
        return kernel_check_fn(check_config, make_sphere_kernel(scenes[0], **kw), finger)
    return kernel_check_fn(check_config, stack_kernels(make_sphere_kernels(scenes, **kw)), finger)
