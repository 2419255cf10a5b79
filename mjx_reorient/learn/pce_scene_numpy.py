"""The scene-aware PCE's forward in numpy (no JAX: the CPU solver loads it fast).

Network config (``model.json`` ``networks.pce``, kind ``"pce_scene"``): ``features`` (the feature
set, :data:`mjx_reorient.batch.segment_features.FEATURE_SET`), ``in_dim``, ``hidden``,
``activation``, ``temperature`` (the feasibility logit is divided by it: calibration on a
validation split), ``p_threshold`` (feasible when the calibrated probability is at least this),
``fail_cost`` (20), ``zclip`` (standardised inputs are clipped to +-zclip; 0: not) and
``feasible_threshold`` (the solver's test ``m_hat < feasible_threshold``,
which for this network is the same decision as ``p >= p_threshold``).

Weights: ``pce/feas/Dense_i/{kernel,bias}`` (logit of feasibility), ``pce/cost/Dense_i/...``
(standardised cost of a feasible segment); with ``trunk: true`` the hidden layers are shared,
``pce/trunk/Dense_i/...``, and each head is its output layer ``pce/<head>/Dense_0/...``;
``pce/norm/x_mean``, ``x_std`` (inputs),
``pce/norm/c_mean``, ``c_std`` (feasible costs).

``m_hat = p * c + (1 - p) * fail_cost`` (the expected cost) where ``p >= p_threshold``, else
``fail_cost``: the solver sums these along a chain; since ``c <= fail_cost - 1`` and
``p >= p_threshold``, a feasible prediction stays below ``fail_cost - p_threshold`` and
``feasible_threshold = fail_cost - p_threshold / 2`` separates them.
"""

from __future__ import annotations

import numpy as np

__all__ = ["KIND", "scene_weight_shapes", "ScenePCEForward"]

KIND = "pce_scene"

_ONE_THREAD_ROWS = 256
"""Batches of at least this many rows run with one BLAS thread (OpenBLAS splitting small GEMMs
over the cores of a loaded CPU is far slower; see ``learn.infer``)."""


def _dims(net: dict) -> list[int]:
    return [int(net["in_dim"]), *[int(h) for h in net["hidden"]], 1]


def scene_weight_shapes(net: dict) -> dict[str, tuple[int, ...]]:
    """Names and shapes of the scene PCE's arrays for network config ``net``."""
    dims = _dims(net)
    out: dict[str, tuple[int, ...]] = {}
    if net.get("trunk"):  # shared hidden layers, one linear output layer per head
        for i in range(len(dims) - 2):
            out[f"pce/trunk/Dense_{i}/kernel"] = (dims[i], dims[i + 1])
            out[f"pce/trunk/Dense_{i}/bias"] = (dims[i + 1],)
        for head in ("feas", "cost"):
            out[f"pce/{head}/Dense_0/kernel"] = (dims[-2], 1)
            out[f"pce/{head}/Dense_0/bias"] = (1,)
    else:
        for head in ("feas", "cost"):
            for i in range(len(dims) - 1):
                out[f"pce/{head}/Dense_{i}/kernel"] = (dims[i], dims[i + 1])
                out[f"pce/{head}/Dense_{i}/bias"] = (dims[i + 1],)
    d = dims[0]
    out.update(
        {
            "pce/norm/x_mean": (d,),
            "pce/norm/x_std": (d,),
            "pce/norm/c_mean": (),
            "pce/norm/c_std": (),
        }
    )
    return out


def _relu(x):
    return np.maximum(x, 0, out=x)


class ScenePCEForward:
    """Both heads in numpy, the input clip in raw units and the standardisation folded into their
    first layers (float32, C-contiguous weights)."""

    def __init__(self, net: dict, w: dict[str, np.ndarray]):
        if net.get("activation", "relu") != "relu":
            raise ValueError(f"activation {net.get('activation')!r}: only relu is exported")
        n_layers = len(net["hidden"]) + 1
        mu = w["pce/norm/x_mean"].astype(np.float64)
        sd = w["pce/norm/x_std"].astype(np.float64)
        self.heads = {}
        self.zclip = float(net.get("zclip", 0.0))
        # clip((x - mu) / sd, -z, z) == (clip(x, mu - z sd, mu + z sd) - mu) / sd for sd > 0: the
        # clip runs on the raw inputs, the standardisation is folded into the first layers
        self.lo = (mu - self.zclip * sd).astype(np.float32)
        self.hi = (mu + self.zclip * sd).astype(np.float32)
        trunk = bool(net.get("trunk"))
        for head in ("feas", "cost"):
            if trunk:  # the trunk's layers, then this head's output layer
                names = [f"pce/trunk/Dense_{i}" for i in range(n_layers - 1)] + [
                    f"pce/{head}/Dense_0"
                ]
            else:
                names = [f"pce/{head}/Dense_{i}" for i in range(n_layers)]
            ks = [w[f"{n}/kernel"].astype(np.float64) for n in names]
            bs = [w[f"{n}/bias"].astype(np.float64) for n in names]
            bs[0] = bs[0] - (mu / sd) @ ks[0]
            ks[0] = ks[0] / sd[:, None]
            if head == "cost":
                cm, cs = float(w["pce/norm/c_mean"]), float(w["pce/norm/c_std"])
                ks[-1], bs[-1] = ks[-1] * cs, bs[-1] * cs + cm
            else:
                t = float(net.get("temperature", 1.0))
                ks[-1], bs[-1] = ks[-1] / t, bs[-1] / t
            self.heads[head] = (
                [np.ascontiguousarray(k, np.float32) for k in ks],
                [np.ascontiguousarray(b, np.float32) for b in bs],
            )
        self.trunk = None
        if trunk:  # the shared layers once, both output columns in one GEMM
            (kf, bf), (kc, bc) = self.heads["feas"], self.heads["cost"]
            self.trunk = (
                kf[:-1],
                bf[:-1],
                np.ascontiguousarray(np.concatenate([kf[-1], kc[-1]], 1)),
                np.concatenate([bf[-1], bc[-1]]),
            )
        self.in_dim = int(net["in_dim"])
        self.p_threshold = float(net.get("p_threshold", 0.5))
        self.fail_cost = float(net.get("fail_cost", 20.0))

    def _mlp(self, head: str, h: np.ndarray) -> np.ndarray:
        ks, bs = self.heads[head]
        last = len(ks) - 1
        for i, (k, b) in enumerate(zip(ks, bs, strict=True)):
            h = h @ k
            h += b
            if i < last:
                h = _relu(h)
        return h[:, 0]

    def parts(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(p_feasible (N,), cost_if_feasible (N,))`` of features ``x`` (N, D)."""
        from mjx_reorient.learn.blas import checked_forward

        return checked_forward(self._parts, x, self.in_dim, _ONE_THREAD_ROWS)

    def _parts(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.zclip:  # standardised inputs clipped: no extrapolation far outside training
            h = np.minimum(np.maximum(h, self.lo), self.hi)  # faster than np.clip with arrays
        if self.trunk is not None:
            ks, bs, k_out, b_out = self.trunk
            for k, b in zip(ks, bs, strict=True):
                h = h @ k
                h += b
                h = _relu(h)
            h = h @ k_out
            h += b_out
            z, c = h[:, 0], h[:, 1]
        else:
            z, c = self._mlp("feas", h), self._mlp("cost", h)
        p = 1.0 / (1.0 + np.exp(-np.clip(z, -30.0, 30.0)))
        return p, np.clip(c, 0.0, self.fail_cost - 1.0)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        p, c = self.parts(x)
        m = p * c + (1.0 - p) * self.fail_cost
        return np.where(p >= self.p_threshold, m, self.fail_cost).astype(np.float32)
