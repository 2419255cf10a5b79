"""The scene-aware PCE (the default): a calibrated feasibility head and a cost head.

Inputs are :func:`mjx_reorient.batch.segment_features.segment_features` (the pose pair plus
clearances of the hand, the arm and the carried object along the straight pieces, reach, flags),
standardised with the training rows' statistics. Two MLPs of the same shape:

* **feasibility**: the logit of "the segment plans", trained with the logistic (binary
  cross-entropy) loss on every segment, then calibrated by a temperature fitted on a validation
  split of held-back *scenes* (negative log-likelihood over a grid), and a decision threshold on
  the calibrated probability chosen there for accuracy;
* **cost**: the standardised cost ``m`` of segments that planned (MSE on feasible rows only).

Either two MLPs or (``ScenePCEConfig.trunk``) one trunk of hidden layers shared by both, each head
one linear output on it.

AdamW, minibatches, the parameters of the best validation loss kept. The numpy forward the
solver uses is :mod:`mjx_reorient.learn.pce_scene_numpy`; this module is training only (JAX).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mjx_reorient.batch.segment_features import FEATURE_SET
from mjx_reorient.errors import InvalidConfig
from mjx_reorient.learn.config import ScenePCEConfig
from mjx_reorient.learn.pce_scene_numpy import KIND, ScenePCEForward

__all__ = ["ScenePCEConfig", "ScenePCE", "train_scene_pce", "split_by_scene"]


@dataclass
class ScenePCE:
    """A trained scene PCE: network config, flat weights (export names) and the numpy forward.

    Attributes:
        network: the ``model.json`` network config (kind ``"pce_scene"``).
        weights: ``{"pce/feas/Dense_0/kernel": ..., ...}`` float32 arrays.
        info: training record (epochs, losses, temperature, wall time, rows).
    """

    network: dict
    weights: dict
    info: dict

    def forward(self) -> ScenePCEForward:
        return ScenePCEForward(self.network, self.weights)

    @property
    def features(self) -> str:
        """The feature set its inputs are (:data:`segment_features.FEATURE_SET`)."""
        return str(self.network["features"])

    @property
    def feasible_threshold(self) -> float:
        """Predicted feasible iff ``self(x) < feasible_threshold`` (as the exported model)."""
        return float(self.network["feasible_threshold"])

    def __call__(self, x) -> np.ndarray:
        """``m_hat`` (N,) of features ``x`` (N, F), the exported model's numpy forward."""
        if getattr(self, "_fwd", None) is None:
            self._fwd = self.forward()
        return self._fwd(np.asarray(x, np.float32))


def split_by_scene(scene_id: np.ndarray, fraction: float, seed: int):
    """Row indices (train, val): a seeded share ``fraction`` of the scenes is held back."""
    scenes = np.unique(scene_id)
    rng = np.random.default_rng([seed, 15])
    n_val = max(1, int(round(fraction * len(scenes))))
    if len(scenes) < 2:
        raise InvalidConfig("the scene PCE needs labels of at least 2 scenes (one held back)")
    val = rng.choice(scenes, size=min(n_val, len(scenes) - 1), replace=False)
    is_val = np.isin(scene_id, val)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def _fit_temperature(logit: np.ndarray, y: np.ndarray) -> float:
    grid = np.exp(np.linspace(np.log(0.2), np.log(5.0), 61))
    best, best_t = np.inf, 1.0
    for t in grid:
        z = logit / t
        nll = np.mean(np.logaddexp(0.0, z) - y * z)
        if nll < best:
            best, best_t = nll, float(t)
    return best_t


def train_scene_pce(cfg: ScenePCEConfig, x, cost, success, scene_id, seed: int) -> ScenePCE:
    """Train both heads on features ``x`` (N, D), costs, success flags and scene rows."""
    import flax.linen as nn
    import jax
    import jax.numpy as jnp
    import optax

    t0 = time.perf_counter()
    x = np.asarray(x, np.float32)
    cost = np.asarray(cost, np.float32)
    y = np.asarray(success, bool)
    tr, va = split_by_scene(np.asarray(scene_id), cfg.val_fraction, seed)
    mu = x[tr].mean(0)
    sd = x[tr].std(0)
    sd = np.where(sd < 1e-6, 1.0, sd).astype(np.float32)
    ok_tr = tr[y[tr]]
    if len(ok_tr) < 2 or y[tr].all():
        raise InvalidConfig("the scene PCE needs both feasible and failed training segments")
    cm, cs = float(cost[ok_tr].mean()), float(max(cost[ok_tr].std(), 1e-3))
    xs = (x - mu) / sd
    if cfg.zclip:
        xs = np.clip(xs, -cfg.zclip, cfg.zclip)
    cz = (cost - cm) / cs

    class MLP(nn.Module):
        hidden: tuple
        outputs: int = 1

        @nn.compact
        def __call__(self, h):
            for w in self.hidden:
                h = nn.relu(nn.Dense(int(w))(h))
            return nn.Dense(self.outputs)(h)

    key = jax.random.key(seed)
    kf, kc, kr = jax.random.split(key, 3)
    x0 = jnp.zeros((1, x.shape[1]))
    if cfg.trunk:  # shared hidden layers, outputs (logit, standardised cost)
        net = MLP(tuple(cfg.hidden), 2)
        params = {"trunk": net.init(kf, x0)["params"]}

        def heads(p, xb):
            out = net.apply({"params": p["trunk"]}, xb)
            return out[..., 0], out[..., 1]
    else:
        net = MLP(tuple(cfg.hidden))
        params = {"feas": net.init(kf, x0)["params"], "cost": net.init(kc, x0)["params"]}

        def heads(p, xb):
            z = net.apply({"params": p["feas"]}, xb)[..., 0]
            return z, net.apply({"params": p["cost"]}, xb)[..., 0]

    opt = optax.adamw(cfg.lr, weight_decay=cfg.weight_decay)
    opt_state = opt.init(params)
    pos_w = 1.0

    def losses(p, xb, yb, cb):
        z, c = heads(p, xb)
        bce = jnp.mean(pos_w * (jnp.logaddexp(0.0, z) - yb * z))
        mse = jnp.sum(yb * (c - cb) ** 2) / jnp.maximum(jnp.sum(yb), 1.0)
        return bce, mse

    def loss(p, xb, yb, cb):
        bce, mse = losses(p, xb, yb, cb)
        return bce + 0.5 * mse

    batch = min(cfg.batch, len(tr))
    nb = max(len(tr) // batch, 1)
    X, Y, C = jnp.asarray(xs[tr]), jnp.asarray(y[tr], jnp.float32), jnp.asarray(cz[tr])
    XV, YV, CV = jnp.asarray(xs[va]), jnp.asarray(y[va], jnp.float32), jnp.asarray(cz[va])

    @jax.jit
    def epoch(p, s, k):
        perm = jax.random.permutation(k, X.shape[0])[: nb * batch].reshape(nb, batch)

        def step(carry, idx):
            p, s = carry
            g = jax.grad(loss)(p, X[idx], Y[idx], C[idx])
            u, s = opt.update(g, s, p)
            return (optax.apply_updates(p, u), s), None

        (p, s), _ = jax.lax.scan(step, (p, s), perm)
        bce, mse = losses(p, XV, YV, CV)
        return p, s, bce, mse

    best, best_p, best_ep, hist = np.inf, params, 0, []
    epochs = max(int(cfg.epochs), -(-int(cfg.min_steps) // nb))
    for ep in range(epochs):
        kr, k = jax.random.split(kr)
        params, opt_state, bce, mse = epoch(params, opt_state, k)
        v = float(bce) + 0.5 * float(mse)
        hist.append(v)
        if v < best:
            best, best_p, best_ep = v, params, ep + 1
    logit_v = np.asarray(heads(best_p, XV)[0])
    temp = _fit_temperature(logit_v, y[va].astype(float))
    p_v = 1.0 / (1.0 + np.exp(-np.clip(logit_v / temp, -30, 30)))
    grid = np.arange(0.2, 0.801, 0.02)
    acc = [((p_v >= g) == y[va]).mean() for g in grid]
    p_thr = float(grid[int(np.argmax(np.asarray(acc) - 1e-9 * np.abs(grid - 0.5)))])
    weights = {}
    if cfg.trunk:  # hidden layers under pce/trunk/, the two output columns as one layer per head
        n_hidden = len(cfg.hidden)
        for layer, d in best_p["trunk"].items():
            i = int(layer.split("_")[1])
            for name, arr in d.items():
                arr = np.asarray(arr, np.float32)
                if i < n_hidden:
                    weights[f"pce/trunk/{layer}/{name}"] = arr
                else:
                    for col, head in enumerate(("feas", "cost")):
                        weights[f"pce/{head}/Dense_0/{name}"] = arr[..., col : col + 1].copy()
    else:
        for head in ("feas", "cost"):
            for layer, d in best_p[head].items():
                for name, arr in d.items():
                    weights[f"pce/{head}/{layer}/{name}"] = np.asarray(arr, np.float32)
    weights.update(
        {
            "pce/norm/x_mean": mu.astype(np.float32),
            "pce/norm/x_std": sd,
            "pce/norm/c_mean": np.asarray(cm, np.float32),
            "pce/norm/c_std": np.asarray(cs, np.float32),
        }
    )
    network = {
        "kind": KIND,
        "features": FEATURE_SET,
        "encoding": "euler",
        "in_dim": int(x.shape[1]),
        "hidden": [int(h) for h in cfg.hidden],
        "trunk": bool(cfg.trunk),
        "activation": "relu",
        "temperature": temp,
        "p_threshold": p_thr,
        "fail_cost": float(cfg.fail_cost),
        "zclip": float(cfg.zclip),
        "feasible_threshold": float(cfg.fail_cost - p_thr / 2.0),
    }
    info = {
        "epochs": epochs,
        "best_epoch": best_ep,
        "best_val_loss": best,
        "temperature": temp,
        "p_threshold": p_thr,
        "val_accuracy": float(max(acc)),
        "rows_train": int(len(tr)),
        "rows_val": int(len(va)),
        "wall_s": time.perf_counter() - t0,
    }
    return ScenePCE(network, weights, info)
