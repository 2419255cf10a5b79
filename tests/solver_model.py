"""A real (untrained) model folder for the solver tests, written by ``learn.export.write_model``.

The PCE is the MLP of the paper's sizes (hidden 100, 10) with seeded random weights and a
normaliser that centres predictions on a feasible segment cost (so the solvers' pruning and
ordering run on real numbers); it needs no JAX. With ``rpp=True`` the RPP network's random Flax
initialisation is exported too (imports JAX; slow). Without an RPP the anytime solver orders the
candidates by the PCE (its documented fallback).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mjx_reorient.batch.encoding import input_dim
from mjx_reorient.learn.export import write_model


def write_test_model(out: str | Path, encoding: str = "euler", seed: int = 0, rpp: bool = False):
    """Export a random-weight model into ``out``; returns the folder."""
    d = input_dim(encoding)
    rng = np.random.default_rng(seed)
    dims = [d, 100, 10, 1]
    params = {
        f"Dense_{i}": {
            "kernel": (rng.normal(size=(dims[i], dims[i + 1])) / np.sqrt(dims[i])).astype(
                np.float32
            ),
            "bias": np.zeros(dims[i + 1], np.float32),
        }
        for i in range(3)
    }
    norm = {
        "x_mean": np.zeros(d, np.float32),
        "x_std": np.ones(d, np.float32),
        "y_mean": np.float32(4.0),
        "y_std": np.float32(1.0),
    }
    net = {
        "kind": "pce_mlp",
        "hidden": [100, 10],
        "activation": "relu",
        "in_dim": d,
        "encoding": encoding,
        "feasible_threshold": 15.0,
    }
    rpp_params = rpp_net = None
    if rpp:
        import jax

        from mjx_reorient.learn import rpp as rpplib
        from mjx_reorient.learn.config import RPPConfig

        cfg = RPPConfig()
        rpp_params = jax.tree_util.tree_map(
            np.asarray, rpplib.init_params(cfg, jax.random.PRNGKey(seed))
        )
        rpp_net = rpplib.network_config(cfg)
    write_model(
        out,
        {"params": params, "norm": norm},
        net,
        rpp_params,
        rpp_net,
        {"note": "random weights for the solver tests", "seed": seed},
    )
    return Path(out)
