"""Stage I: the Path Cost Estimator (PCE), an MLP from a segment's encoding to its cost ``m``.

The network (the paper's Sec. IV-A) maps the encoded start/goal tcp poses of a segment (12-D in
the paper's encoding; :mod:`mjx_reorient.batch.encoding` adds the carrying flag and the object's
extents) to the segment's cost ``m`` (``0.1 * path_len``, 20 on failure). Inputs and the target
are standardised with the training set's statistics (:class:`Normalizer`, stored with the model),
and the net is trained with Adam on the mean squared error of the standardised cost.

Pure core: :func:`init_state` and the jitted epoch of :func:`make_epoch_fn` (a ``lax.scan`` over
shuffled minibatches, then a validation pass that keeps the best parameters) are functions of
arrays, so a sweep can ``jax.vmap`` them over seeds and learning rates (the learning rate lives in
the optimizer state through ``optax.inject_hyperparams``). The shell :func:`train_pce` adds the
epoch loop, logging, checkpoints and resume; :func:`eval_pce` computes the paper's Table I.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import partial
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.learn.config import PCEConfig
from mjx_reorient.learn.pce_eval import PCEData, PCEEval, eval_pce, load_pce_data

__all__ = [
    "PCENet",
    "Normalizer",
    "PCEState",
    "PCEData",
    "PCEEval",
    "PCEParams",
    "PCEResult",
    "TRACES",
    "network_config",
    "fit_normalizer",
    "load_pce_data",
    "init_state",
    "make_epoch_fn",
    "predict",
    "train_pce",
    "finetune_pce",
    "tune_threshold",
    "eval_pce",
]

_ACT = {"relu": nn.relu, "tanh": jnp.tanh, "gelu": nn.gelu, "silu": nn.silu}

_LOSS = {
    "mse": jnp.square,
    "l1": jnp.abs,
    "huber": lambda r: optax.huber_loss(r, delta=1.0),
}

TRACES = {"epoch": 0, "predict": 0}
"""Python traces of the jitted epoch and forward (tests assert they stay at one per shape)."""


class PCENet(nn.Module):
    """MLP ``(..., D) -> (...)``: hidden Dense layers with ``activation``, then one linear output."""

    hidden: tuple[int, ...] = (100, 10)
    activation: str = "relu"

    @nn.compact
    def __call__(self, x):
        act = _ACT[self.activation]
        for h in self.hidden:
            x = act(nn.Dense(int(h))(x))
        return nn.Dense(1)(x)[..., 0]


def network_config(cfg: PCEConfig, in_dim: int, encoding: str) -> dict:
    """JSON-able description of the network, enough to rebuild it (saved beside checkpoints)."""
    return {
        "kind": "pce_mlp",
        "hidden": [int(h) for h in cfg.hidden],
        "activation": cfg.activation,
        "in_dim": int(in_dim),
        "encoding": encoding,
        "feasible_threshold": float(cfg.feasible_threshold),
    }


@struct.dataclass
class Normalizer:
    """Standardisation of inputs and target, fitted on the training split.

    Attributes:
        x_mean, x_std: (D,) per-column mean and standard deviation (1 for constant columns).
        y_mean, y_std: () mean and standard deviation of the cost ``m``.
    """

    x_mean: jax.Array
    x_std: jax.Array
    y_mean: jax.Array
    y_std: jax.Array


def fit_normalizer(x: np.ndarray, y: np.ndarray) -> Normalizer:
    """Statistics of ``x`` (N, D) and ``y`` (N,) as float32 (std floored; constant columns get 1)."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    xs = x.std(0)
    xs = np.where(xs < 1e-6, 1.0, xs)
    ys = float(y.std()) if y.std() > 1e-6 else 1.0
    f = np.float32
    return Normalizer(
        jnp.asarray(x.mean(0), f), jnp.asarray(xs, f), jnp.asarray(y.mean(), f), jnp.asarray(ys, f)
    )


@struct.dataclass
class PCEState:
    """The whole training state, one pytree (checkpointed as is).

    Attributes:
        params: network parameters.
        opt_state: optimizer state (holds the learning rate, so it can differ across a vmap).
        best_params: parameters of the epoch with the lowest validation loss so far.
        best_val: () that validation loss (standardised MSE; +inf before the first epoch).
        key: (2,) uint32 PRNG key data, split once per epoch.
        epoch: () int32 epochs done.
    """

    params: Any
    opt_state: Any
    best_params: Any
    best_val: jax.Array
    key: jax.Array
    epoch: jax.Array


def make_optimizer(cfg: PCEConfig) -> optax.GradientTransformation:
    """Adam (AdamW when ``weight_decay > 0``) with the learning rate as an injected hyperparameter."""
    if cfg.weight_decay > 0:
        return optax.inject_hyperparams(optax.adamw)(
            learning_rate=cfg.lr, weight_decay=cfg.weight_decay
        )
    return optax.inject_hyperparams(optax.adam)(learning_rate=cfg.lr)


def init_state(
    cfg: PCEConfig, in_dim: int, key: jax.Array, lr: jax.Array | None = None
) -> PCEState:
    """Fresh training state (pure; vmappable over ``key`` and ``lr``).

    Args:
        cfg: network and optimizer settings.
        in_dim: D, the input width.
        key: a PRNG key (typed or raw).
        lr: optional learning rate overriding ``cfg.lr`` (a traced scalar under vmap).
    """
    key = jax.random.wrap_key_data(key) if key.dtype == jnp.uint32 else key
    k_init, k_run = jax.random.split(key)
    net = PCENet(tuple(cfg.hidden), cfg.activation)
    params = net.init(k_init, jnp.zeros((1, in_dim), jnp.float32))["params"]
    opt_state = make_optimizer(cfg).init(params)
    if lr is not None:
        opt_state.hyperparams["learning_rate"] = jnp.asarray(lr, jnp.float32)
    return PCEState(
        params=params,
        opt_state=opt_state,
        best_params=params,
        best_val=jnp.asarray(jnp.inf, jnp.float32),
        key=jax.random.key_data(k_run),
        epoch=jnp.asarray(0, jnp.int32),
    )


def make_epoch_fn(cfg: PCEConfig, n_train: int):
    """The pure epoch ``(state, x, y, xv, yv) -> (state, train_loss, val_loss)``.

    ``x`` (N, D) and ``y`` (N,) are the standardised training data, ``xv`` / ``yv`` the
    standardised validation data (may be empty: then ``best_params`` follows ``params``). The
    epoch shuffles with the state's key, scans Adam steps over ``n_train // batch`` minibatches
    and keeps the parameters with the lowest validation loss. Not jitted: the caller jits (or
    vmaps, then jits) it once.
    """
    net = PCENet(tuple(cfg.hidden), cfg.activation)
    opt = make_optimizer(cfg)
    batch = min(int(cfg.batch), int(n_train))
    n_batches = max(int(n_train) // batch, 1)

    def mse(params, xb, yb):
        return jnp.mean(_LOSS[cfg.loss](net.apply({"params": params}, xb) - yb))

    def step(carry, idx):
        params, opt_state, x, y = carry
        loss, grads = jax.value_and_grad(mse)(params, x[idx], y[idx])
        updates, opt_state = opt.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state, x, y), loss

    def epoch(state: PCEState, x, y, xv, yv):
        TRACES["epoch"] += 1
        key, k_perm = jax.random.split(jax.random.wrap_key_data(state.key))
        perm = jax.random.permutation(k_perm, x.shape[0])[: n_batches * batch]
        (params, opt_state, _, _), losses = jax.lax.scan(
            step, (state.params, state.opt_state, x, y), perm.reshape(n_batches, batch)
        )
        val = mse(params, xv, yv) if xv.shape[0] else jnp.mean(losses)
        better = val < state.best_val
        best_params = jax.tree.map(
            lambda new, old: jnp.where(better, new, old), params, state.best_params
        )
        new = PCEState(
            params=params,
            opt_state=opt_state,
            best_params=best_params,
            best_val=jnp.where(better, val, state.best_val),
            key=jax.random.key_data(key),
            epoch=state.epoch + 1,
        )
        return new, jnp.mean(losses), val

    return epoch


def predict(net_cfg: dict, params, norm: Normalizer, x: jax.Array) -> jax.Array:
    """Predicted cost ``m_hat`` (N,) of raw (unstandardised) inputs ``x`` (N, D)."""
    TRACES["predict"] += 1
    net = PCENet(tuple(net_cfg["hidden"]), net_cfg["activation"])
    z = net.apply({"params": params}, (x - norm.x_mean) / norm.x_std)
    return z * norm.y_std + norm.y_mean


@struct.dataclass
class PCEParams:
    """A trained PCE as later stages use it: ``p(x)`` is ``m_hat`` (N,) of raw inputs (N, D).

    A pytree (``params``, ``norm``) with the network's shape as static fields, so it can be passed
    into jitted functions; stage III returns a fine-tuned copy (:func:`finetune_pce`).
    """

    params: Any
    norm: Normalizer
    hidden: tuple[int, ...] = struct.field(pytree_node=False, default=(100, 10))
    activation: str = struct.field(pytree_node=False, default="relu")
    encoding: str = struct.field(pytree_node=False, default="euler")
    feasible_threshold: float = struct.field(pytree_node=False, default=15.0)

    def __call__(self, x: jax.Array) -> jax.Array:
        return predict(self.network(), self.params, self.norm, x)

    @property
    def in_dim(self) -> int:
        return int(self.norm.x_mean.shape[-1])

    def network(self) -> dict:
        """The network config (as :func:`network_config`)."""
        return {
            "kind": "pce_mlp",
            "hidden": [int(h) for h in self.hidden],
            "activation": self.activation,
            "in_dim": self.in_dim,
            "encoding": self.encoding,
            "feasible_threshold": float(self.feasible_threshold),
        }

    def to_tree(self) -> dict:
        """Plain dict pytree ``{"params", "norm": {...}}`` (what is checkpointed and exported)."""
        n = self.norm
        return {
            "params": self.params,
            "norm": {"x_mean": n.x_mean, "x_std": n.x_std, "y_mean": n.y_mean, "y_std": n.y_std},
        }

    @classmethod
    def from_tree(cls, tree: dict, network: dict) -> PCEParams:
        """Inverse of :meth:`to_tree` given the network config."""
        n = tree["norm"]
        f = jnp.float32
        return cls(
            params=jax.tree.map(lambda a: jnp.asarray(a, f), tree["params"]),
            norm=Normalizer(
                *(jnp.asarray(n[k], f) for k in ("x_mean", "x_std", "y_mean", "y_std"))
            ),
            hidden=tuple(int(h) for h in network["hidden"]),
            activation=str(network["activation"]),
            encoding=str(network["encoding"]),
            feasible_threshold=float(network["feasible_threshold"]),
        )


def finetune_pce(
    p: PCEParams,
    x: np.ndarray,
    cost: np.ndarray,
    steps: int,
    lr: float,
    key: jax.Array,
    batch: int = 64,
) -> tuple[PCEParams, float]:
    """Fine-tune ``p`` on real segment costs (stage III): ``steps`` Adam steps on minibatches.

    The standardisation is kept (the network's output units do not move). Returns the new
    :class:`PCEParams` and the mean standardised MSE of the last ``min(steps, 10)`` steps.

    Args:
        p: the current PCE.
        x: (N, D) encoded segments; cost: (N,) their real costs ``m``.
        steps: gradient steps (minibatches drawn with replacement).
        lr: Adam learning rate.
        key: PRNG key.
        batch: minibatch size (at most N).
    """
    if len(x) == 0 or steps <= 0:
        return p, float("nan")
    new_params, losses = _finetune(
        p.params,
        p.norm,
        jnp.asarray(x, jnp.float32),
        jnp.asarray(cost, jnp.float32),
        key,
        jnp.float32(lr),
        hidden=tuple(p.hidden),
        activation=p.activation,
        steps=int(steps),
        batch=int(min(batch, len(x))),
    )
    return p.replace(params=new_params), float(jnp.mean(losses[-10:]))


@partial(jax.jit, static_argnames=("hidden", "activation", "steps", "batch"))
def _finetune(params, norm, x, cost, key, lr, *, hidden, activation, steps, batch):
    net = PCENet(hidden, activation)
    opt = optax.inject_hyperparams(optax.adam)(learning_rate=lr)
    xs = (x - norm.x_mean) / norm.x_std
    ys = (cost - norm.y_mean) / norm.y_std

    def loss(prm, idx):
        return jnp.mean((net.apply({"params": prm}, xs[idx]) - ys[idx]) ** 2)

    def step(carry, k):
        prm, st = carry
        idx = jax.random.randint(k, (batch,), 0, xs.shape[0])
        val, g = jax.value_and_grad(loss)(prm, idx)
        upd, st = opt.update(g, st, prm)
        return (optax.apply_updates(prm, upd), st), val

    (params, _), losses = jax.lax.scan(
        step, (params, opt.init(params)), jax.random.split(key, steps)
    )
    return params, losses


@dataclass
class PCEResult:
    """What :func:`train_pce` returns.

    Attributes:
        pce: the best-validation network (the one exported), as :class:`PCEParams`.
        epochs: epochs done in all (including those before a resume).
        train_loss: last epoch's standardised training MSE.
        val_loss: best standardised validation MSE.
        wall_s: seconds of training in this process.
    """

    pce: PCEParams
    epochs: int
    train_loss: float
    val_loss: float
    wall_s: float


def _split(data: PCEData, cfg: PCEConfig, seed: int):
    n = len(data.x)
    order = np.random.default_rng([seed, 1]).permutation(n)
    n_val = int(round(cfg.val_fraction * n)) if cfg.val_fraction > 0 else 0
    n_val = min(n_val, n - 1)
    return order[: n - n_val], order[n - n_val :]


def tune_threshold(
    m_hat: np.ndarray, success: np.ndarray, default: float, lo: float = 5.0, hi: float = 19.5
) -> float:
    """The threshold on ``m_hat`` in [lo, hi] (step 0.25) that best predicts ``success``.

    Ties go to the value nearest ``default``; with no samples, ``default``.
    """
    if len(m_hat) == 0:
        return float(default)
    grid = np.arange(lo, hi + 1e-9, 0.25)
    acc = ((np.asarray(m_hat)[None, :] < grid[:, None]) == np.asarray(success)[None, :]).mean(1)
    best = np.flatnonzero(acc >= acc.max() - 1e-12)
    return float(grid[best[np.argmin(np.abs(grid[best] - default))]])


def check_encoding(cfg: PCEConfig, data: PCEData) -> str:
    """The encoding the model is trained for (``cfg.encoding`` or the labels')."""
    if cfg.encoding not in ("auto", data.encoding):
        raise InvalidConfig(
            f"pce.encoding {cfg.encoding!r} does not match the labels' {data.encoding!r} "
            f"({data.source}); load them with load_pce_data(..., encoding={cfg.encoding!r})"
        )
    return data.encoding


def data_encoding(cfg: PCEConfig) -> str | None:
    """What :func:`load_pce_data` should be given for ``cfg``: None (stored ``x``) or a name."""
    return None if cfg.encoding == "auto" else cfg.encoding


def standardized_split(cfg: PCEConfig, data: PCEData, seed: int):
    """The training / validation split of ``data`` (``cfg.val_fraction``, seeded), standardised
    with the training rows' statistics.

    Returns:
        ``(encoding, norm, (train_rows, val_rows), (x, y), (x_val, y_val))``: the encoding
        trained for, the :class:`Normalizer`, the row indices of each part, and the standardised
        inputs (N, D) and targets (N,) of each part.
    """
    encoding = check_encoding(cfg, data)
    tr, va = _split(data, cfg, seed)
    norm = fit_normalizer(data.x[tr], data.cost[tr])

    def std(idx):
        x = (jnp.asarray(data.x[idx]) - norm.x_mean) / norm.x_std
        return x, (jnp.asarray(data.cost[idx]) - norm.y_mean) / norm.y_std

    return encoding, norm, (tr, va), std(tr), std(va)


def train_pce(cfg: PCEConfig, data: PCEData, seed: int, run=None, stage: str = "pce") -> PCEResult:
    """Train the PCE on ``data`` (the training split); resumes from ``run``'s last checkpoint.

    Args:
        cfg: stage I settings.
        data: the training split (a share ``cfg.val_fraction`` is held back for validation).
        seed: PRNG seed of initialisation, split and shuffling.
        run: a :class:`~mjx_reorient.learn.run.RunContext` (None: no logs, no checkpoints).
        stage: stage name for logs and checkpoints.
    """
    encoding, norm, (tr, va), (x, y), (xv, yv) = standardized_split(cfg, data, seed)
    net_cfg = network_config(cfg, data.x.shape[1], encoding)
    state = init_state(cfg, data.x.shape[1], jax.random.key(seed))
    start = 0
    if run is not None and run.checkpointer.latest_step(stage) is not None:
        state, start, saved_net, _ = run.checkpointer.restore(stage, state)
        if saved_net != net_cfg:
            raise InvalidConfig(
                f"{run.checkpointer.root / stage}: checkpoint network {saved_net} differs from the "
                f"config's {net_cfg}; use a new run name"
            )
    epoch_fn = jax.jit(make_epoch_fn(cfg, len(tr)))
    log = run.logger(stage, resume_step=start) if run is not None else None
    t0 = time.perf_counter()
    train_loss = val = float("nan")
    done_here = 0
    it = (
        run.progress(stage, cfg.epochs, initial=start)
        if run is not None
        else range(start, cfg.epochs)
    )
    for ep in it:
        state, tl, vl = epoch_fn(state, x, y, xv, yv)
        done_here += 1
        done = ep + 1
        if done % cfg.log_every == 0 or done == cfg.epochs:
            train_loss, val = float(tl), float(vl)
            if log is not None:
                log.log(
                    done, train_loss=train_loss, val_loss=val, best_val_loss=float(state.best_val)
                )
        if run is not None and (done % cfg.ckpt_every == 0 or done == cfg.epochs):
            run.checkpointer.save(stage, done, state, net_cfg, extra={"encoding": encoding})
        if run is not None:
            run.check_stop(done_here)
    if log is not None:
        log.close()
        run.plot(stage)
    pce = PCEParams(
        params=state.best_params,
        norm=norm,
        hidden=tuple(int(h) for h in cfg.hidden),
        activation=cfg.activation,
        encoding=encoding,
        feasible_threshold=float(cfg.feasible_threshold),
    )
    if cfg.tune_threshold and len(va):
        m_val = np.asarray(jax.jit(pce.__call__)(jnp.asarray(data.x[va])))
        pce = pce.replace(
            feasible_threshold=tune_threshold(m_val, data.success[va], cfg.feasible_threshold)
        )
    return PCEResult(
        pce=pce,
        epochs=int(state.epoch),
        train_loss=train_loss,
        val_loss=float(state.best_val),
        wall_s=time.perf_counter() - t0,
    )
