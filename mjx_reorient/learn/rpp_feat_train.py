"""Stage II for the fast RPP (:mod:`~mjx_reorient.learn.rpp_feat`): DQN on the PCE's reward tables.

    python -m mjx_reorient.learn.rpp_feat_train --pool out/rpp_pool_feat --pce models/paper_mlp \\
        --out out/rpp_feat_model

An episode is one problem and one decision (a candidate pose), so every transition is terminal
and the DQN target ``r + gamma * (1 - done) * max Q_target`` **is the reward itself**: there is no
bootstrap, and a target network would not change it (none is kept). The reward of every
candidate of a pool problem is known from ONE batched PCE call over all its grasp pairs
(:func:`~mjx_reorient.learn.rpp_pool.reward_table`), so the replay buffer holds whole problems
and each update regresses ``Q(s, a)`` on ``r(s, a)`` for every valid candidate ``a`` of a minibatch
of problems at once. The paper's update is kept: replay (uniform minibatches of stored problems),
Huber loss (delta 1), AdamW (lr 1e-4, betas (0.9, 0.99), weight decay 2^-5).

Problems are split by seed into training and validation (``val_frac``); the weights kept are those
of the best validation score (the share of problems whose greedy choice has the maximal reward,
ties broken by the mean reward of the choice). :func:`export` writes a model folder: the base
model's PCE and this RPP (``networks.rpp.kind = "rpp_feat"``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mjx_reorient.learn.rpp_feat import FEATURES, KIND
from mjx_reorient.learn.rpp_pool import K_MAX, POOL_VERSION, reward_table, segment_inputs

__all__ = ["FeatTrainConfig", "pool_tables", "train", "greedy_scores", "export"]


@dataclass(frozen=True)
class FeatTrainConfig:
    """Settings of the fast RPP's training."""

    hidden: tuple[int, ...] = (64, 64)
    """Hidden widths of the MLP."""
    lr: float = 1e-4
    """AdamW learning rate (the paper's)."""
    weight_decay: float = 2.0**-5
    """AdamW weight decay (the paper's)."""
    betas: tuple[float, float] = (0.9, 0.99)
    """AdamW betas."""
    huber_delta: float = 1.0
    """Huber loss delta."""
    batch: int = 32
    """Problems per update (all their valid candidates regressed)."""
    steps: int = 30_000
    """Updates."""
    eval_every: int = 1_000
    """Updates between validation scores."""
    val_frac: float = 0.15
    """Share of the pool's problems held out for validation (by seed)."""
    seed: int = 0
    """Initialisation and minibatch seed."""
    fail_cost: float = 800.0
    """Plan metric charged to a failed candidate (as :func:`learn.episodes.reward`)."""
    cost_div: float = 100.0
    """Reward scale of the plan metric (as :func:`learn.episodes.reward`)."""


def pool_tables(entries: list[dict], pce, cfg: FeatTrainConfig):
    """Features, rewards and validity of every pool problem, padded to :data:`K_MAX` rows with
    the goal in the last row: ``X`` (E, K, F), ``R`` (E, K), ``V`` (E, K) bool. ``pce`` is a
    loaded model (``learn.infer.ReorientModel``): its PCE prices every problem's segments in one
    call."""
    xs = [segment_inputs(e, pce.encoding) for e in entries]
    m = np.asarray(pce.pce(np.concatenate(xs)), float) if sum(map(len, xs)) else np.zeros(0)
    n_f = len(FEATURES)
    X = np.zeros((len(entries), K_MAX, n_f), np.float32)
    R = np.zeros((len(entries), K_MAX), np.float32)
    V = np.zeros((len(entries), K_MAX), bool)
    i = 0
    for j, (e, x) in enumerate(zip(entries, xs, strict=True)):
        k = int(e["n_cand"])
        r = reward_table(
            e, m[i : i + len(x)], pce.feasible_threshold, fail_cost=cfg.fail_cost,
            cost_div=cfg.cost_div,
        )  # fmt: skip
        i += len(x)
        rows = np.r_[np.arange(k - 1), K_MAX - 1]  # goal in the last row
        X[j, rows], R[j, rows], V[j, rows] = e["feats"], r, True
    return X, R, V


def greedy_scores(q: np.ndarray, R: np.ndarray, V: np.ndarray) -> dict:
    """Share of problems whose greedy choice (max ``q`` over valid rows) has the maximal reward,
    and the mean reward of that choice."""
    qq = np.where(V, q, -np.inf)
    a = qq.argmax(1)
    got = R[np.arange(len(R)), a]
    best = np.where(V, R, -np.inf).max(1)
    return {"best": float(np.mean(got >= best - 1e-6)), "reward": float(np.mean(got))}


def _forward_np(params, x):
    h = (x - params["x_mean"]) / params["x_std"]
    n = len([k for k in params if k.endswith("/kernel")])
    for i in range(n):
        h = h @ params[f"Dense_{i}/kernel"] + params[f"Dense_{i}/bias"]
        if i < n - 1:
            h = np.maximum(h, 0.0)
    return h[..., 0]


def train(X, R, V, seeds, cfg: FeatTrainConfig = FeatTrainConfig(), log=print):
    """Train the MLP (module docstring); returns ``(params as numpy arrays, history)``."""
    import jax
    import jax.numpy as jnp
    import optax

    seeds = np.asarray(seeds)
    order = np.argsort((seeds * 2654435761) % (2**32))  # a fixed shuffle of the seeds
    n_val = max(1, int(round(cfg.val_frac * len(seeds))))
    val, tr = order[:n_val], order[n_val:]
    flat = X[V]
    mu = flat.mean(0)
    sd = np.maximum(flat.std(0), 1e-3)
    dims = [X.shape[-1], *cfg.hidden, 1]
    key = jax.random.key(cfg.seed)
    params = {}
    for i in range(len(dims) - 1):
        key, k = jax.random.split(key)
        lim = np.sqrt(6.0 / (dims[i] + dims[i + 1]))
        params[f"Dense_{i}/kernel"] = jax.random.uniform(
            k, (dims[i], dims[i + 1]), minval=-lim, maxval=lim
        )
        params[f"Dense_{i}/bias"] = jnp.zeros(dims[i + 1])
    opt = optax.adamw(cfg.lr, b1=cfg.betas[0], b2=cfg.betas[1], weight_decay=cfg.weight_decay)
    state = opt.init(params)
    Xn = jnp.asarray((X - mu) / sd)
    Rj, Vj = jnp.asarray(R), jnp.asarray(V, jnp.float32)

    def q_of(p, x):
        h = x
        for i in range(len(dims) - 1):
            h = h @ p[f"Dense_{i}/kernel"] + p[f"Dense_{i}/bias"]
            if i < len(dims) - 2:
                h = jax.nn.relu(h)
        return h[..., 0]

    @jax.jit
    def step(p, s, idx):
        def loss_fn(p):
            q = q_of(p, Xn[idx])
            # One-step episodes: the target is the reward (module docstring).
            lo = optax.huber_loss(q, Rj[idx], delta=cfg.huber_delta) * Vj[idx]
            return lo.sum() / Vj[idx].sum()

        loss, g = jax.value_and_grad(loss_fn)(p)
        upd, s = opt.update(g, s, p)
        return optax.apply_updates(p, upd), s, loss

    rng = np.random.default_rng(cfg.seed)
    hist, best, best_p = [], (-1.0, -np.inf), None
    t0 = time.perf_counter()
    losses = []
    for it in range(1, cfg.steps + 1):
        idx = jnp.asarray(rng.choice(tr, size=min(cfg.batch, len(tr)), replace=True))
        params, state, loss = step(params, state, idx)
        losses.append(float(loss)) if it % 50 == 0 else None
        if it % cfg.eval_every == 0 or it == cfg.steps:
            q = np.asarray(q_of(params, Xn))
            sv, st = greedy_scores(q[val], R[val], V[val]), greedy_scores(q[tr], R[tr], V[tr])
            row = {"step": it, "loss": float(np.mean(losses)) if losses else None,
                   "train_best": st["best"], "val_best": sv["best"], "val_reward": sv["reward"],
                   "t_s": time.perf_counter() - t0}  # fmt: skip
            losses = []
            hist.append(row)
            if log is not None:
                log(json.dumps(row))
            if (sv["best"], sv["reward"]) > best:
                best = (sv["best"], sv["reward"])
                best_p = jax.tree.map(np.asarray, params)
    out = {k: np.asarray(v, np.float32) for k, v in best_p.items()}
    out["x_mean"], out["x_std"] = mu.astype(np.float32), sd.astype(np.float32)
    return out, {"history": hist, "n_train": len(tr), "n_val": len(val), "best_val": best}


def export(base_model: str | Path, out_dir: str | Path, params: dict, cfg, provenance: dict):
    """A model folder: the base model's PCE (and its other arrays, minus any old RPP) plus this
    RPP; ``model.json`` records the RPP's config, training figures and provenance."""
    from mjx_reorient.learn.infer import sha256

    base, out = Path(base_model), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = json.loads((base / "model.json").read_text())
    with np.load(base / meta["weights"].get("file", "weights.npz")) as z:
        w = {k: z[k] for k in z.files if not k.startswith("rpp/")}
    w.update({f"rpp/{k}": v for k, v in params.items()})
    np.savez(out / "weights.npz", **w)
    meta["networks"]["rpp"] = {
        "kind": KIND, "features": list(FEATURES), "hidden": list(cfg.hidden), "m": 5, "n": 6,
    }  # fmt: skip
    meta["weights"] = {
        "file": "weights.npz",
        "sha256": sha256(out / "weights.npz"),
        "arrays": {k: list(v.shape) for k, v in w.items()},
    }
    meta.setdefault("provenance", {})["rpp_feat"] = provenance
    (out / "model.json").write_text(json.dumps(meta, indent=1, sort_keys=True, default=str))
    for extra in ("README.md",):
        if (base / extra).is_file() and not (out / extra).exists():
            shutil.copy(base / extra, out / extra)
    return out


def main(argv=None) -> int:
    from mjx_reorient.learn.infer import load_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pool", default="out/rpp_pool_feat", help="folder of rpp_pool entries")
    ap.add_argument(
        "--pce", default="models/paper_mlp", help="model folder whose (pose-encoded) PCE prices"
    )
    ap.add_argument("--out", required=True, help="model folder to write")
    ap.add_argument("--steps", type=int, default=FeatTrainConfig.steps)
    ap.add_argument(
        "--save-tables", default=None, help="also write the priced tables (X, R, V, seeds) here"
    )
    args = ap.parse_args(argv)
    files = sorted(Path(args.pool).glob(f"v{POOL_VERSION}_train_*.npz"))
    if not files:
        print(f"rpp_feat_train: error: no pool entries in {args.pool}", file=sys.stderr)
        return 2
    entries = []
    for f in files:
        with np.load(f) as z:
            entries.append({k: z[k] for k in z.files})
    cfg = FeatTrainConfig(steps=args.steps)
    model = load_model(args.pce)
    t = time.perf_counter()
    X, R, V = pool_tables(entries, model, cfg)
    t_tab = time.perf_counter() - t
    seeds = [int(e["seed"]) for e in entries]
    if args.save_tables:
        build_s = [float(e["build_s"]) for e in entries]
        np.savez_compressed(args.save_tables, X=X, R=R, V=V, seeds=seeds, build_s=build_s)
    params, info = train(X, R, V, seeds, cfg)
    prov = {
        "config": asdict(cfg),
        "n_problems": len(entries),
        "pool": str(args.pool),
        "pool_version": POOL_VERSION,
        "pce_model": str(args.pce),
        "pce_sha256": model.meta.get("weights", {}).get("sha256"),
        "reward_tables_s": t_tab,
        "build_s_total": float(sum(float(e["build_s"]) for e in entries)),
        "train": info,
    }
    out = export(args.pce, args.out, params, cfg, prov)
    print(f"{len(entries)} problems; best validation {info['best_val']}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
