"""How deterministic are the PCE's solver-domain labels? (issue 15 item 2, session 8)

Relabels a sample of an existing labels folder's segments (the same queries: same scenes, poses,
grasps, rebuilt by ``sample_queries`` from the folder's config) with the label pipeline's own
:class:`~mjx_reorient.batch.segment_labels.SegmentLabeller` under other run seeds (the seed
drives the random IK restarts and the transit planner's keys), and with the folder's own seed
(reproduction check). Prints JSON: per relabel seed the agreement of feasibility with the stored
labels, the stage of the disagreements, the cost spread on segments feasible under both, and the
Bayes-error estimate of "predict the stored label from the segment" over all labels of a segment.

    nice -n 10 .venv/bin/python experiments/pce_ceiling.py out/e15/labels_unseen2 \
        --n 1500 --seeds 173 90001 90002 --out out/s8_pce/ceiling.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from mjx_reorient.batch.label_config import LabelConfig, object_names
from mjx_reorient.batch.queries import SceneSet, sample_queries
from mjx_reorient.batch.segment_labels import STAGES, SegmentLabeller
from mjx_reorient.motion.sequence import SequenceConfig


def _stage_counts(stage: np.ndarray) -> dict:
    return {STAGES[s]: int(c) for s, c in zip(*np.unique(stage, return_counts=True), strict=True)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("labels", help="a solver-domain labels folder (its test split)")
    ap.add_argument("--n", type=int, default=1500, help="segments relabelled (first usable ones)")
    ap.add_argument("--seeds", type=int, nargs="+", required=True)
    ap.add_argument("--chunk", type=int, default=512)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    d = Path(a.labels)
    cfg = LabelConfig.from_dict(json.loads((d / "config.json").read_text())["config"])
    with np.load(d / "test.npz") as z:
        stored = {k: z[k] for k in ("index", "success", "cost", "stage", "kind")}
    keep = np.flatnonzero(stored["kind"] >= 0)[: a.n]
    idx = stored["index"][keep]
    t0 = time.perf_counter()
    scenes = SceneSet(cfg.scene_seeds, object_names(cfg.objects), cfg.n_clutter)
    q_all = sample_queries(scenes, cfg.seed, idx)
    assert np.array_equal(q_all.kind, stored["kind"][keep]), "queries rebuilt differ"
    setup_s = time.perf_counter() - t0
    labels = {
        "stored": {
            "success": stored["success"][keep],
            "cost": stored["cost"][keep],
            "stage": stored["stage"][keep],
        }
    }
    timing = {}
    for s in a.seeds:
        lab = SegmentLabeller(scenes, SequenceConfig(), cfg.planner, cfg.ik_seeds, s, "cpu")
        t0 = time.perf_counter()
        parts = []
        for lo in range(0, len(idx), a.chunk):
            sub = sample_queries(scenes, cfg.seed, idx[lo : lo + a.chunk])
            parts.append(lab.label(sub))
        timing[str(s)] = time.perf_counter() - t0
        labels[str(s)] = {
            k: np.concatenate([p[k] for p in parts]) for k in ("success", "cost", "stage")
        }
        print(
            f"seed {s}: {timing[str(s)]:.0f} s, feasible {labels[str(s)]['success'].mean():.4f}",
            flush=True,
        )
    ref = labels["stored"]
    out = {
        "labels": str(d),
        "n": int(len(idx)),
        "setup_s": setup_s,
        "label_s": timing,
        "stored_feasible": float(ref["success"].mean()),
        "stored_failures": _stage_counts(ref["stage"][~ref["success"]]),
        "per_seed": {},
    }
    for s in a.seeds:
        o = labels[str(s)]
        dis = o["success"] != ref["success"]
        both = o["success"] & ref["success"]
        rel = np.abs(o["cost"][both] - ref["cost"][both]) / np.maximum(ref["cost"][both], 1e-9)
        out["per_seed"][str(s)] = {
            "feasible": float(o["success"].mean()),
            "agreement": float(1 - dis.mean()),
            "disagree": int(dis.sum()),
            "stored_ok_now_fail": _stage_counts(o["stage"][dis & ref["success"]]),
            "stored_fail_now_ok": _stage_counts(ref["stage"][dis & ~ref["success"]]),
            "stage_changed_among_failures": int(
                ((o["stage"] != ref["stage"]) & ~o["success"] & ~ref["success"]).sum()
            ),
            "cost_identical": float(np.mean(o["cost"][both] == ref["cost"][both])),
            "cost_rel_diff_median": float(np.median(rel)) if len(rel) else None,
            "cost_rel_diff_p90": float(np.quantile(rel, 0.9)) if len(rel) else None,
            "cost_abs_diff_median": float(np.median(np.abs(o["cost"][both] - ref["cost"][both]))),
        }
    # Bayes error of predicting one label draw from the segment, estimated from the K draws of
    # the seeds that differ from the stored one (plus the stored): per segment p = mean success;
    # the unbiased estimate of min(p, 1-p) is not available for small K, so report both the
    # plug-in (biased low) and the pairwise disagreement bound (Bayes error >= disagreement / 2).
    draws = [ref["success"]] + [labels[str(s)]["success"] for s in a.seeds if s != cfg.seed]
    m = np.stack(draws).astype(float)
    p = m.mean(0)
    k = len(draws)
    pair = (p * (1 - p) * 2 * k / (k - 1)).mean() if k > 1 else float("nan")
    out["draws"] = k
    out["plugin_bayes_error"] = float(np.minimum(p, 1 - p).mean())
    out["pairwise_disagreement"] = float(pair)
    out["bayes_error_lower_bound"] = float(pair / 2)
    out["any_draw_flips"] = float(((p > 0) & (p < 1)).mean())
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        Path(a.out).with_suffix(".npz"),
        index=idx,
        **{f"{k_}_{f}": v[f] for k_, v in labels.items() for f in ("success", "cost", "stage")},
    )
    Path(a.out).write_text(json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
