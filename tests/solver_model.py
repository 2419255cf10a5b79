"""A real (untrained) model folder for the solver tests, in the format ``learn.infer`` reads.

The PCE is the MLP of the paper's sizes (hidden 100, 10) with seeded random weights and a
normaliser that centres predictions on a feasible segment cost; without an RPP network the
anytime solver orders candidates by the PCE (its documented fallback).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mjx_reorient.batch.encoding import input_dim
from mjx_reorient.learn.infer import FORMAT, sha256


def write_pce_model(out: str | Path, encoding: str = "euler", seed: int = 0) -> Path:
    """Write ``model.json`` + ``weights.npz`` of a random-weight PCE into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    d = input_dim(encoding)
    net = {
        "kind": "pce_mlp",
        "hidden": [100, 10],
        "activation": "relu",
        "in_dim": d,
        "encoding": encoding,
        "feasible_threshold": 15.0,
    }
    rng = np.random.default_rng(seed)
    dims = [d, 100, 10, 1]
    w = {}
    for i in range(3):
        w[f"pce/params/Dense_{i}/kernel"] = (
            rng.normal(size=(dims[i], dims[i + 1])) / np.sqrt(dims[i])
        ).astype(np.float32)
        w[f"pce/params/Dense_{i}/bias"] = np.zeros(dims[i + 1], np.float32)
    w["pce/norm/x_mean"] = np.zeros(d, np.float32)
    w["pce/norm/x_std"] = np.ones(d, np.float32)
    w["pce/norm/y_mean"] = np.float32(4.0)
    w["pce/norm/y_std"] = np.float32(1.0)
    np.savez(out / "weights.npz", **w)
    meta = {
        "format": FORMAT,
        "encoding": encoding,
        "networks": {"pce": net},
        "weights": {
            "file": "weights.npz",
            "sha256": sha256(out / "weights.npz"),
            "arrays": {k: list(v.shape) for k, v in w.items()},
        },
        "provenance": {"note": "random weights for the solver tests", "seed": seed},
    }
    (out / "model.json").write_text(json.dumps(meta, indent=1))
    return out
