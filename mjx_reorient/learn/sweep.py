"""Hyperparameter sweeps of the PCE: a grid, several configurations trained at once with ``jax.vmap``.

For every (hidden widths, epochs) of the grid, all (learning rate, seed) pairs share the network's
shapes, so their training states are stacked and one jitted ``vmap`` of the epoch
(:func:`mjx_reorient.learn.pce.make_epoch_fn`) trains them together; the learning rate is a leaf
of the optimizer state (``optax.inject_hyperparams``), and each member gets its own key. The
train/validation split and the standardisation are the same for all members (from
``split_seed``), so members differ only in what is swept.

Each member is scored by its best-validation parameters on the test split (and on unseen labels
when given): Table I's success-prediction rate and average error. :func:`run_sweep` writes
``results.csv`` (one row per member), ``results.md`` (median over seeds per configuration,
sorted by unseen, else test, success rate) and returns the markdown.
"""

from __future__ import annotations

import csv
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.learn.config import PCEConfig
from mjx_reorient.learn.pce import (
    PCEParams,
    init_state,
    load_pce_data,
    make_epoch_fn,
    standardized_split,
    tune_threshold,
)

__all__ = ["SweepSpec", "train_group", "run_sweep"]


@dataclass(frozen=True)
class SweepSpec:
    """The grid of a PCE sweep."""

    hidden: tuple[tuple[int, ...], ...] = ((100, 10), (256, 64), (256, 256))
    """Hidden widths to try (one vmapped group each)."""
    lr: tuple[float, ...] = (1e-3, 3e-3, 1e-2)
    """Adam learning rates (vmapped within a group)."""
    seeds: tuple[int, ...] = (0, 1)
    """Seeds of initialisation and shuffling (vmapped within a group)."""
    epochs: tuple[int, ...] = (300,)
    """Epoch counts to try (one group each)."""
    batch: int = 128
    """Minibatch size."""
    activation: str = "relu"
    """Hidden activation."""
    loss: tuple[str, ...] = ("mse",)
    """Regression losses to try (one group each; ``PCEConfig.loss``)."""
    split_seed: int = 0
    """Seed of the shared train/validation split."""

    def __post_init__(self):
        if not (self.hidden and self.lr and self.seeds and self.epochs):
            raise InvalidConfig("sweep: every grid axis needs at least one value")
        if any(v <= 0 for v in self.lr) or any(e < 1 for e in self.epochs):
            raise InvalidConfig("sweep: learning rates must be > 0 and epochs >= 1")


def train_group(
    cfg: PCEConfig, data, lrs: np.ndarray, seeds: np.ndarray, split_seed: int = 0
) -> tuple[list[PCEParams], np.ndarray, float]:
    """Train ``len(lrs)`` members of one shape together (``lrs[i]`` with ``seeds[i]``).

    Returns:
        (the members' best-validation :class:`PCEParams`, their best validation MSE (G,),
        wall seconds of the whole group).
    """
    encoding, norm, (tr, va), (x, y), (xv, yv) = standardized_split(cfg, data, split_seed)
    keys = jax.vmap(jax.random.key)(jnp.asarray(seeds, jnp.uint32))
    t0 = time.perf_counter()
    states = jax.vmap(lambda k, lr: init_state(cfg, data.x.shape[1], k, lr))(
        keys, jnp.asarray(lrs, jnp.float32)
    )
    epoch = jax.jit(jax.vmap(make_epoch_fn(cfg, len(tr)), in_axes=(0, None, None, None, None)))
    for _ in range(cfg.epochs):
        states, _, _ = epoch(states, x, y, xv, yv)
    best_val = np.asarray(states.best_val)
    wall = time.perf_counter() - t0
    members = []
    for i in range(len(lrs)):
        p = PCEParams(
            params=jax.tree.map(lambda a, i=i: a[i], states.best_params),
            norm=norm,
            hidden=tuple(cfg.hidden),
            activation=cfg.activation,
            encoding=encoding,
            feasible_threshold=cfg.feasible_threshold,
        )
        if cfg.tune_threshold and len(va):
            m_val = np.asarray(jax.jit(p.__call__)(jnp.asarray(data.x[va])))
            thr = tune_threshold(m_val, data.success[va], cfg.feasible_threshold)
            p = p.replace(feasible_threshold=thr)
        members.append(p)
    return members, best_val, wall


def _score(p: PCEParams, data) -> tuple[float, float]:
    m_hat = np.asarray(jax.jit(p.__call__)(jnp.asarray(data.x)), np.float64)
    ok = (m_hat < p.feasible_threshold) == data.success
    return 100.0 * float(ok.mean()), float(np.abs(m_hat - data.cost).mean())


def run_sweep(
    spec: SweepSpec,
    labels_dir: str | Path,
    out_dir: str | Path,
    unseen_dir: str | Path | None = None,
    base: PCEConfig | None = None,
) -> str:
    """Run the grid, write ``results.csv`` / ``results.md`` into ``out_dir``, return the markdown."""
    base = base or PCEConfig()
    enc = None if base.encoding == "auto" else base.encoding
    train = load_pce_data(labels_dir, "train", enc)
    test = load_pce_data(labels_dir, "test", enc)
    unseen = load_pce_data(unseen_dir, "test", enc) if unseen_dir else None
    for name, d in (("test", test), ("unseen", unseen)):
        if d is not None and d.x.shape[1] != train.x.shape[1]:
            raise InvalidConfig(
                f"sweep: {name} labels are {d.x.shape[1]}-D, training labels {train.x.shape[1]}-D"
            )
    pairs = [(lr, s) for lr in spec.lr for s in spec.seeds]
    lrs = np.array([p[0] for p in pairs], np.float32)
    seeds = np.array([p[1] for p in pairs], np.int64)
    rows = []
    grid = [(h, e, lo) for h in spec.hidden for e in spec.epochs for lo in spec.loss]
    for gi, (hidden, epochs, loss) in enumerate(grid):
        print(
            f"sweep group {gi + 1}/{len(grid)}: hidden {hidden}, {epochs} epochs, loss {loss}, "
            f"{len(pairs)} members vmapped",
            file=sys.stderr,
            flush=True,
        )
        cfg = replace(
            base,
            hidden=tuple(hidden),
            epochs=int(epochs),
            batch=spec.batch,
            activation=spec.activation,
            loss=loss,
        )
        members, best_val, wall = train_group(cfg, train, lrs, seeds, spec.split_seed)
        for (lr, seed), p, bv in zip(pairs, members, best_val, strict=True):
            row = {
                "hidden": "x".join(str(h) for h in hidden),
                "epochs": int(epochs),
                "loss": loss,
                "lr": float(lr),
                "seed": int(seed),
                "val_loss": float(bv),
                "threshold": p.feasible_threshold,
                "group_wall_s": round(wall, 2),
                "group_size": len(pairs),
            }
            row["test_success"], row["test_error"] = _score(p, test)
            if unseen is not None:
                row["unseen_success"], row["unseen_error"] = _score(p, unseen)
            rows.append(row)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "results.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    md = _markdown(rows, unseen is not None, labels_dir, unseen_dir)
    (out / "results.md").write_text(md)
    return md


def _markdown(rows: list[dict], has_unseen: bool, labels_dir, unseen_dir) -> str:
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["hidden"], r["epochs"], r["loss"], r["lr"]), []).append(r)
    keys = ["val_loss", "threshold", "test_success", "test_error"] + (
        ["unseen_success", "unseen_error"] if has_unseen else []
    )
    agg = []
    for (hidden, epochs, loss, lr), rs in groups.items():
        a = {"hidden": hidden, "epochs": epochs, "loss": loss, "lr": lr, "seeds": len(rs)}
        a.update({k: float(np.median([r[k] for r in rs])) for k in keys})
        a["group_wall_s"] = rs[0]["group_wall_s"]
        a["group_size"] = rs[0]["group_size"]
        agg.append(a)
    sort_key = "unseen_success" if has_unseen else "test_success"
    agg.sort(key=lambda a: -a[sort_key])
    head = f"PCE sweep on {labels_dir}" + (f", unseen {unseen_dir}" if has_unseen else "")
    cols = ["hidden", "epochs", "loss", "lr", "seeds"] + keys + ["group_wall_s", "group_size"]
    lines = [
        f"{head}; medians over seeds; success in %, error mean |m_hat - m| in m units.",
        "",
        "| " + " | ".join(cols) + " |",
        "|" + "---|" * len(cols),
    ]
    for a in agg:
        cells = []
        for c in cols:
            v = a[c]
            cells.append(f"{v:.4g}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
