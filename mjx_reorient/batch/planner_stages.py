"""The batched planner's jitted stages, by name, each compiled once per argument shape.

A stage is named ``kind:static:...:carry`` (``carry`` "1" when some query of the call carries an
object, so the empty-hand calls compile the cheaper checker):

* ``straight:carry`` (:func:`~mjx_reorient.batch.validation.straight_stage`),
* ``rrt_init:batch``, ``rrt:low:carry``, ``shrink:batch`` (:mod:`~mjx_reorient.batch.rrt`:
  the slots, a refilled phase down to ``low`` running slots, the compaction into ``batch``),
* ``shortcut:width:block:carry`` (:func:`~mjx_reorient.batch.shortcut.shortcut_stage`),
* ``validate:carry`` (:func:`~mjx_reorient.batch.validation.validate_stage`).

With a mesh every stage runs per device under ``shard_map`` (``sharding.per_shard``), the
checker's parameters and the PRNG key whole on each device.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_reorient.batch import rrt, sharding, stage_cache
from mjx_reorient.batch.backends import CheckFn
from mjx_reorient.batch.planner_config import BatchedPlannerConfig
from mjx_reorient.batch.shortcut import shortcut_stage
from mjx_reorient.batch.validation import straight_stage, validate_stage

__all__ = ["PlannerStages"]


class PlannerStages:
    """The jitted stages of one planner (see the module docstring).

    Args:
        check_fn: the batched collision checker.
        config: the planner's settings (static in every stage).
        lower, upper: (7,) float32 joint limits for sampling [rad].
        mesh: a 1-D mesh with axis ``"q"``, or None for one device.

    ``compile_s`` sums the seconds spent compiling (or loading a stage from the on-disk stage
    cache, :mod:`~mjx_reorient.batch.stage_cache`), over the planner's life.
    """

    def __init__(
        self,
        check_fn: CheckFn,
        config: BatchedPlannerConfig,
        lower: np.ndarray,
        upper: np.ndarray,
        mesh=None,
    ):
        self.check_fn = check_fn
        self.config = config
        self.mesh = mesh
        self._lo, self._hi = jnp.asarray(lower), jnp.asarray(upper)
        self._fns: dict = {}
        self._compiled: dict = {}
        self.compile_s = 0.0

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

    def call(self, name: str, *args):
        """Run stage ``name`` on ``args``, compiling it first for a new shape signature.

        Returns ``(outputs, compile_s)``: the stage's outputs (not waited for) and the seconds
        this call spent compiling (0 when it was compiled before).
        """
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
            key = self._disk_key(sig)
            fn = None if key is None else stage_cache.load(key)
            if fn is None:
                fn = self._fn(name).lower(*args).compile()
                if key is not None:
                    stage_cache.store(key, fn)
            compile_s = time.perf_counter() - t0
            self._compiled[sig] = fn
            self.compile_s += compile_s
        return fn(*args), compile_s

    def _disk_key(self, sig) -> str | None:
        """The stage cache's key of a signature, or None (a checker without a key, a mesh)."""
        if (
            self.check_fn.key is None
            or self.mesh is not None
            or stage_cache.folder() is None
            or not stage_cache.supported()
        ):
            return None
        name, treedef, shapes = sig
        parts = (
            name,
            stage_cache.treedef_text(treedef),
            shapes,
            repr(sorted(self.config.to_dict().items())),
            np.asarray(self._lo).tolist(),
            np.asarray(self._hi).tolist(),
            self.check_fn.key,
        )
        return stage_cache.entry_key(parts)
