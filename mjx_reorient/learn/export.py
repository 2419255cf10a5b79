"""Export trained networks into the folder :func:`mjx_reorient.learn.infer.load_model` reads.

The driver (:mod:`mjx_reorient.learn.train`) saves what is to be exported after each stage as the
checkpoints ``ckpt/model_pce/<k>/`` and ``ckpt/model_rpp/<k>/`` (``k`` = the stage that produced
it, so stage III's fine-tuned PCE replaces stage I's), each a plain dict pytree
(``{"params": ..., "norm": ...}`` for the PCE, ``{"params": ...}`` for the RPP) with the network
config beside it. :func:`export_run` reads the latest of each without any training code (Orbax
restores plain dicts without a target) and :func:`write_model` writes ``weights.npz`` (every array
under its flattened ``/``-joined name) and then ``model.json`` (format, encoding, network configs,
array shapes, SHA-256 of the weights, provenance).
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np

from mjx_reorient.errors import InvalidModel, MissingCheckpoint
from mjx_reorient.learn.infer import FORMAT, sha256

__all__ = [
    "flatten",
    "unflatten",
    "write_model",
    "export_run",
    "merge_pce",
    "MODEL_PCE",
    "MODEL_RPP",
]

MODEL_PCE = "model_pce"
"""Checkpoint stage holding the PCE to export."""
MODEL_RPP = "model_rpp"
"""Checkpoint stage holding the RPP to export."""


def flatten(tree: Any, prefix: str) -> dict[str, np.ndarray]:
    """Nested dicts (or flax FrozenDicts) of arrays -> ``{"prefix/a/b": array}`` (float32 kept)."""
    out: dict[str, np.ndarray] = {}

    def rec(node, path):
        if hasattr(node, "items"):
            for k, v in node.items():
                rec(v, f"{path}/{k}")
        elif isinstance(node, (list, tuple)):
            for i, v in enumerate(node):
                rec(v, f"{path}/{i}")
        else:
            out[path] = np.asarray(node)

    rec(tree, prefix)
    return out


def unflatten(arrays: dict[str, np.ndarray], prefix: str) -> dict:
    """Inverse of :func:`flatten` for dict trees: ``{"prefix/a/b": x}`` -> ``{"a": {"b": x}}``."""
    out: dict = {}
    for name, v in arrays.items():
        parts = name.split("/")
        if parts[0] != prefix:
            continue
        node = out
        for p in parts[1:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = v
    return out


def _git_commit() -> str | None:
    try:
        r = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).resolve().parent,
        )
        return r.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def write_model(
    out_dir: str | Path,
    pce: dict,
    pce_net: dict,
    rpp: dict | None = None,
    rpp_net: dict | None = None,
    provenance: dict | None = None,
    solver: dict | None = None,
) -> Path:
    """Write ``weights.npz`` and ``model.json`` into ``out_dir``.

    Args:
        out_dir: model folder (created).
        pce: ``{"params": flax params, "norm": {"x_mean", "x_std", "y_mean", "y_std"}}``.
        pce_net: the PCE's network config (:func:`mjx_reorient.learn.pce.network_config`).
        rpp: ``{"params": ...}`` of the RPP, or None for a PCE-only model.
        rpp_net: the RPP's network config (JSON-able), required with ``rpp``.
        provenance: JSON-able training provenance (run, config, labels, evaluation).
        solver: the solver settings ``model.json`` carries (``{"pce_from": ...}``), or None.

    Returns:
        The path of ``model.json``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    arrays = flatten(pce, "pce")
    networks = {"pce": pce_net}
    if rpp is not None:
        if rpp_net is None:
            raise InvalidModel("export: an RPP needs its network config")
        arrays.update(flatten(rpp, "rpp"))
        networks["rpp"] = rpp_net
    tmp = out / "weights.npz.tmp"
    with tmp.open("wb") as f:
        np.savez(f, **arrays)
    os.replace(tmp, out / "weights.npz")
    meta = {
        "format": FORMAT,
        "encoding": pce_net["encoding"],
        "networks": networks,
        "weights": {
            "file": "weights.npz",
            "sha256": sha256(out / "weights.npz"),
            "arrays": {k: list(v.shape) for k, v in sorted(arrays.items())},
        },
        "provenance": {
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "commit": _git_commit(),
            **(provenance or {}),
        },
    }
    if solver is not None:
        meta["solver"] = solver
    tmpj = out / "model.json.tmp"
    tmpj.write_text(json.dumps(meta, indent=1, sort_keys=True))
    os.replace(tmpj, out / "model.json")
    return out / "model.json"


def _restore_plain(ckpt_root: Path, stage: str) -> tuple[dict, dict, int] | None:
    from mjx_reorient.learn.checkpoint import Checkpointer

    ck = Checkpointer(ckpt_root)
    step = ck.latest_step(stage)
    if step is None:
        return None
    import orbax.checkpoint as ocp

    d = ckpt_root / stage / f"{step:012d}"
    try:
        state = ocp.StandardCheckpointer().restore(d / "state")
    except (ValueError, KeyError, FileNotFoundError) as e:
        raise MissingCheckpoint(f"{d}: cannot restore ({type(e).__name__}: {e})") from None
    net = json.loads((d / "network.json").read_text())
    return state, net, step


def _scene_run(run: Path) -> bool:
    """Whether the run's stage I made a scene PCE (``ckpt/model_pce_scene``)."""
    return (run / "ckpt" / "model_pce_scene" / "info.json").is_file()


def _scene_pce(run: Path) -> tuple[dict, dict, int] | None:
    """The scene PCE of a run (``ckpt/model_pce_scene``), or None if absent or rejected."""
    d = run / "ckpt" / "model_pce_scene"
    info = d / "info.json"
    if not info.is_file():
        return None
    meta = json.loads(info.read_text())
    if not meta.get("export", meta.get("gate_passed", False)):
        return None  # rejected by its gate (and the run did not ask to keep it)
    with np.load(d / "weights.npz") as z:
        tree = unflatten({k: z[k] for k in z.files}, "pce")
    return tree, json.loads((d / "network.json").read_text()), 1


def export_run(run_dir: str | Path, out_dir: str | Path) -> Path:
    """Export the latest ``model_pce`` (required) and ``model_rpp`` checkpoints of a run.

    Raises:
        MissingCheckpoint: the run has no exportable PCE (stage I not finished).
    """
    run = Path(run_dir).absolute()
    if not run.is_dir():
        raise MissingCheckpoint(f"{run}: no such run folder")
    pce = _restore_plain(run / "ckpt", MODEL_PCE) if not _scene_run(run) else _scene_pce(run)
    if pce is None:
        raise MissingCheckpoint(
            f"{run}: no finished PCE to export (ckpt/{MODEL_PCE} missing; run stage I first)"
        )
    rpp = _restore_plain(run / "ckpt", MODEL_RPP)
    prov: dict = {"run_dir": str(run), "pce_from_stage": pce[2]}
    for name in ("config.json", "eval_pce.json"):
        p = run / name
        if p.is_file():
            prov[name.removesuffix(".json")] = json.loads(p.read_text())
    if rpp is not None:
        prov["rpp_from_stage"] = rpp[2]
    return write_model(
        out_dir,
        pce[0],
        pce[1],
        rpp[0] if rpp else None,
        rpp[1] if rpp else None,
        provenance=prov,
    )


def merge_pce(run_dir: str | Path, base_model: str | Path, out_dir: str | Path) -> Path:
    """Write ``out_dir``: the PCE of run ``run_dir`` (its exported or scene PCE) with the RPP of
    the model ``base_model`` (kept as it is, its provenance under ``provenance.rpp_source``).

    For shipping a retrained PCE before the RPP is retrained on top of it. The base's ``solver``
    settings of ``model.json`` (``pce_from``) are kept.
    """
    run = Path(run_dir).absolute()
    pce = _scene_pce(run) if _scene_run(run) else _restore_plain(run / "ckpt", MODEL_PCE)
    if pce is None:
        raise MissingCheckpoint(f"{run}: no PCE that passed its gate to ship")
    base = Path(base_model)
    meta = json.loads((base / "model.json").read_text())
    with np.load(base / meta["weights"].get("file", "weights.npz")) as z:
        rpp = unflatten({k: z[k] for k in z.files}, "rpp")
    rpp_net = meta["networks"].get("rpp")
    if rpp_net is None:  # the base model has no (or a switched-off) RPP: the PCE alone
        rpp = {}
    prov: dict = {"run_dir": str(run), "pce_from_stage": pce[2]}
    for name in ("config.json", "eval_pce.json"):
        p = run / name
        if p.is_file():
            prov[name.removesuffix(".json")] = json.loads(p.read_text())
    prov["rpp_source"] = {"model": str(base), "provenance": meta.get("provenance", {})}
    tmp = Path(str(out_dir) + ".tmp")
    write_model(
        tmp,
        pce[0],
        pce[1],
        rpp or None,
        rpp_net if rpp else None,
        provenance=prov,
        solver=meta.get("solver"),  # the base's solver settings (pce_from) stay with the folder
    )
    out = Path(out_dir)
    if out.exists():
        import shutil

        for extra in out.iterdir():  # keep the folder's other files (its README)
            if extra.name not in ("model.json", "weights.npz") and not (tmp / extra.name).exists():
                shutil.copy2(extra, tmp / extra.name)
        shutil.rmtree(out)
    tmp.rename(out)
    return out / "model.json"
