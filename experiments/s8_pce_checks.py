"""Issue 15 item 2, session 8: the straight pieces' collision checks as PCE inputs.

``features DIR [DIR ...]``: the columns of :mod:`mjx_reorient.batch.segment_checks` of each solver
labels folder's rows (the rows ``label_features`` keeps), cached as
``out/s8_pce/checks/<folder>_<split>.npz`` with their time per segment (scene build excluded,
the IK memo of the scene features cleared per scene: a cold call).

``train``: the shipped recipe (trunk [128, 32], seed 1) on ``scene2`` + these columns of the
training folders; ``eval``: it beside the shipped model (scene2 only), the same recipe retrained
on scene2 alone, "always feasible" and 15-NN on held-out folders, the metrics of ``eval-pce``.

    nice -n 10 .venv/bin/python experiments/s8_pce_checks.py features out/e15/train_b*
    nice -n 10 .venv/bin/python experiments/s8_pce_checks.py train --out out/s8_pce/model_checks
    nice -n 10 .venv/bin/python experiments/s8_pce_checks.py eval out/s8_pce/labels_unseen3
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

CACHE = Path(os.environ.get("S8_CHECKS_CACHE", "out/s8_pce/checks_v2"))  # v1: 6fdf67e
TRAIN = [f"out/e15/train_b{i}" for i in range(10)]


def _cache(d: Path, split: str) -> Path:
    return CACHE / f"{d.name}_{split}.npz"


def features(d: Path, split: str) -> dict:
    """The check columns of folder ``d``'s ``split`` (cached)."""
    from mjx_reorient.batch import label_features as lf
    from mjx_reorient.batch import segment_checks as sc
    from mjx_reorient.batch import segment_features as sf
    from mjx_reorient.world.problem import SampleConfig, sample_problem

    c = _cache(d, split)
    if c.is_file():
        with np.load(c) as z:
            return {k: z[k] for k in z.files}
    lab, _ = lf.load_rows(d, split)
    cfg = json.loads((d / "config.json").read_text())["config"]
    keep = np.flatnonzero(np.asarray(lab["kind"]) >= 0)
    scenes = lf._scenes(d, cfg)
    x = np.zeros((len(keep), len(sc.CHECK_NAMES)), np.float32)
    feat_s = build_s = scene2_s = 0.0
    for s, rows, g, seg in lf.scene_segments(d, lab, keep):
        t0 = time.perf_counter()
        prob = sample_problem(
            int(scenes[s]["seed"]),
            SampleConfig(n_clutter=int(cfg["n_clutter"])),
            object_name=scenes[s]["object"],
        )
        ck = sc.scene_checker(prob)
        build_s += time.perf_counter() - t0
        sf.clear_memo()  # cold: scene2's features first (their IK memo is what a solver has)
        if split == "test":  # timed on the held-out folders only (the training ones: cold)
            t0 = time.perf_counter()
            sf.segment_features(g, seg)
            scene2_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        x[rows] = sc.check_features(ck, seg)
        feat_s += time.perf_counter() - t0
    out = {
        "x": x,
        "feat_s": np.asarray(feat_s),
        "build_s": np.asarray(build_s),
        "scene2_s": np.asarray(scene2_s),
        "n": np.asarray(len(keep)),
    }
    CACHE.mkdir(parents=True, exist_ok=True)
    np.savez(c, **out)
    return out


def load(dirs, split: str):
    """scene2 features (LabelFeatures) with the check columns appended, and the stages."""
    from mjx_reorient.batch.label_features import LabelFeatures, label_features

    parts, stages = [], []
    for i, d in enumerate(dirs):
        f = label_features(d, split)
        x = np.concatenate([f.x, features(Path(d), split)["x"]], axis=1)
        parts.append(LabelFeatures(**{**f.__dict__, "x": x, "scene_id": f.scene_id + 100000 * i}))
        lab = np.load(Path(d) / f"{split}.npz")
        stages.append(lab["stage"][lab["kind"] >= 0])
    kw = {
        k: np.concatenate([getattr(p, k) for p in parts])
        for k in LabelFeatures.__dataclass_fields__
        if k != "source"
    }
    return LabelFeatures(**kw, source="+checks"), np.concatenate(stages)


def train(out: Path, seed: int, with_checks: bool) -> None:
    from mjx_reorient.learn.config import ScenePCEConfig
    from mjx_reorient.learn.pce_scene import train_scene_pce

    tr, _ = load(TRAIN, "train")
    x = tr.x if with_checks else tr.x[:, :74]
    cfg = ScenePCEConfig(hidden=(128, 32), trunk=True)
    pce = train_scene_pce(cfg, x, tr.cost, tr.success, tr.scene_id, seed)
    pce.network["features"] = "scene2+checks" if with_checks else "scene2"
    out.mkdir(parents=True, exist_ok=True)
    np.savez(out / "weights.npz", **pce.weights)
    (out / "network.json").write_text(
        json.dumps({"network": pce.network, "info": pce.info}, indent=1)
    )
    print(json.dumps(pce.info))


def _forward(d: Path):
    from mjx_reorient.learn.pce_scene_numpy import ScenePCEForward

    net = json.loads((d / "network.json").read_text())["network"]
    with np.load(d / "weights.npz") as z:
        w = {k: z[k] for k in z.files}
    return ScenePCEForward(net, w)


def _pred(fwd, x):
    from mjx_reorient.learn.pce_baselines import Prediction

    p, c = fwd.parts(x)
    t0 = time.perf_counter()
    for _ in range(20):
        fwd.parts(x)
    us = (time.perf_counter() - t0) / 20 / len(x) * 1e6
    feas = p >= fwd.p_threshold
    m = np.where(feas, p * c + (1 - p) * fwd.fail_cost, fwd.fail_cost)
    return Prediction(feas, 1 - p, c, m, us)


def evaluate(held: list[str], models: list[str]) -> None:
    from mjx_reorient.batch.label_features import LabelFeatures
    from mjx_reorient.batch.segment_features import feature_names
    from mjx_reorient.batch.segment_labels import STAGES
    from mjx_reorient.learn.infer import load_model
    from mjx_reorient.learn.pce_baselines import baselines, metrics

    tr, _ = load(TRAIN, "train")
    te, stage = load(held, "test")
    preds = {}
    shipped = load_model("models/default")._pce
    preds["shipped models/default"] = _pred(shipped, te.x[:, :74])
    for m in models:
        f = _forward(Path(m))
        preds[m] = _pred(f, te.x[:, : f.in_dim])
    n2 = len(feature_names())  # the baselines see scene2 only, as in eval-pce
    b = baselines(
        LabelFeatures(**{**tr.__dict__, "x": tr.x[:, :n2]}),
        LabelFeatures(**{**te.__dict__, "x": te.x[:, :n2]}),
        feature_names(),
    )
    preds["always feasible"] = b["constant"]
    preds["15-NN (scene2)"] = b["knn"]
    rows = {}
    for name, p in preds.items():
        r = metrics(p, te.cost, te.success)
        fail = ~te.success
        r["missed_failures_by_stage"] = {
            STAGES[s]: f"{int((p.feasible & (stage == s)).sum())}/{int((stage == s).sum())}"
            for s in np.unique(stage[fail])
        }
        r["false_failures"] = int((~p.feasible & te.success).sum())
        rows[name] = r
    print(
        json.dumps(
            {"held": held, "n": int(len(te)), "feasible": float(te.success.mean()), "rows": rows},
            indent=1,
            default=float,
        )
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("features")
    f.add_argument("dirs", nargs="+")
    f.add_argument("--split", default=None)
    t = sub.add_parser("train")
    t.add_argument("--out", required=True)
    t.add_argument("--seed", type=int, default=1)
    t.add_argument("--no-checks", action="store_true")
    e = sub.add_parser("eval")
    e.add_argument("held", nargs="+")
    e.add_argument("--models", nargs="*", default=[])
    a = ap.parse_args()
    if a.cmd == "features":
        for d in a.dirs:
            d = Path(d)
            split = a.split or (
                "test" if (d / "test.npz").is_file() and "unseen" in d.name else "train"
            )
            r = features(d, split)
            n = int(r["n"])
            print(
                f"{d} {split}: {n} rows, checks {float(r['feat_s']) / n * 1e3:.3f} ms/segment, "
                f"scene2 {float(r.get('scene2_s', np.nan)) / n * 1e3:.3f} ms/segment cold "
                f"(scene build {float(r['build_s']):.1f} s)",
                flush=True,
            )
    elif a.cmd == "train":
        train(Path(a.out), a.seed, not a.no_checks)
    else:
        evaluate(a.held, a.models)


if __name__ == "__main__":
    main()
