"""The paper's Table I: the PCE's success-prediction rate, average error and time per prediction,
against real planning's time per query, on held-out samples of the training scenes and on unseen
scenes and objects.

    .venv/bin/python experiments/table1_pce.py --model models/paper_mlp \\
        --real-n 40 \\
        --out experiments/results/2026-12-15/table1

PCE figures: ``learn.pce_eval.eval_pce`` on the ``test`` split of each labels folder (re-encoded
from its stored tcp poses with the model's encoding; feasible iff ``m_hat`` < the model's
threshold), timed on the exported numpy forward and on a jitted JAX forward (single segment and
one batched call over the whole split; medians of ``--repeats`` calls). Real planning, in the same
run: ``experiments/labels_vs_sequencer.py`` plans ``--real-n`` solver-domain segment queries one
at a time with ``motion.sequence.Sequencer`` (mink IK + OMPL, the solvers' own planner) and its
seconds / query are the baseline (``--real-n 0`` reuses ``<out>/real_planning.json``); the labels'
own batched wall time per label (from ``metadata.json``) is given beside it. Writes
``<out>/table1.csv``, ``<out>/table1.png`` and the ``table1`` section of ``RESULTS.md``.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
ROOT = HERE.parent

from table2_single import model_dir, write_section  # noqa: E402

PAPER = {"success_rate": 88.9, "avg_error": 5.67, "ms": 1.18, "real_s": 2.83}


def evaluate(model_path: Path, labels: Path, repeats: int) -> dict:
    import numpy as np

    from mjx_reorient.learn.infer import load_model
    from mjx_reorient.learn.pce_eval import eval_pce, load_pce_data

    model = load_model(model_path)
    if model.features != "pose":
        # A scene PCE (the default since issue 15) reads the segment features of
        # batch.segment_features; only solver-domain labels have them; numpy forward only.
        from mjx_reorient.batch.label_features import load_features
        from mjx_reorient.learn.pce_eval import PCEData

        f = load_features(str(labels), "test")
        data = PCEData(f.x, f.cost, f.success, model.features, str(labels))
        ev = eval_pce(model.pce, data, model.feasible_threshold, "numpy", repeats).to_dict()
        ev["ms_per_prediction_jax"] = ev["ms_single_jax"] = float("nan")
    else:
        # Always re-encoded from the stored tcp poses with today's code: older label sets store
        # x of the same encoding name with another angle wrap (labels_random_eu: up to 2 pi off).
        data = load_pce_data(labels, "test", model.encoding)
        ev = eval_pce(model.pce, data, model.feasible_threshold, "numpy", repeats).to_dict()
        import jax

        from mjx_reorient.learn.export import unflatten
        from mjx_reorient.learn.pce import PCEParams

        p = PCEParams.from_tree(unflatten(model.weights, "pce"), model.meta["networks"]["pce"])
        fj = jax.jit(lambda x: p(x))
        evj = eval_pce(lambda x: np.asarray(fj(x)), data, model.feasible_threshold, "jax", repeats)
        ev["ms_per_prediction_jax"] = evj.ms_per_prediction
        ev["ms_single_jax"] = evj.ms_single
    mp = labels / "metadata.json"
    meta = json.loads(mp.read_text()) if mp.is_file() else {}
    n_lab = meta.get("n_train", 0) + meta.get("n_test", 0)
    ev["labels_s_per_label"] = meta.get("timing", {}).get("total_s", float("nan")) / max(n_lab, 1)
    ev["labels"] = str(labels)
    return ev


def real_planning(out: Path, n: int) -> dict:
    cache = out / "real_planning.json"
    if n > 0:
        subprocess.run(
            [sys.executable, str(HERE / "labels_vs_sequencer.py"), "--n", str(n)]
            + ["--out", str(cache)],
            check=True,
            cwd=ROOT,
        )
    if not cache.exists():
        return {}
    d = json.loads(cache.read_text())
    d["s_per_query"] = d["seconds"]["sequencer"] / max(d["n_compared"], 1)
    return d


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=None)
    ap.add_argument(
        "--sets",
        nargs="+",
        default=[
            "held-out, solver-domain=out/labels_solver_v2",
            "unseen, solver-domain=out/labels_solver_v2_unseen",
            "held-out, solver-domain, every hand-free grasp=out/labels_solver",
            "unseen, solver-domain, every hand-free grasp=out/labels_solver_unseen",
            "held-out, random poses=out/labels_random_eu",
            "unseen, random poses=out/labels_random_eu_unseen",
        ],
        help="NAME=LABELS_DIR test sets; names with 'unseen' are judged against the targets",
    )
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--real-n", type=int, default=40, help="segments planned for the baseline")
    ap.add_argument("--out", default="experiments/results/2026-12-15/table1")
    ap.add_argument("--results-md", default=str(ROOT / "RESULTS.md"))
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    model = model_dir(args.model)
    rows = []
    for item in args.sets:
        split, _, labels = item.rpartition("=")
        ev = evaluate(model, Path(labels).resolve(), args.repeats)
        ev["split"] = split
        rows.append(ev)
        print(json.dumps(ev), flush=True)
    real = real_planning(out, args.real_n)
    keys = ["split"] + [k for k in rows[0] if k != "split"]
    with (out / "table1.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    (out / "table1.json").write_text(json.dumps({"rows": rows, "real_planning": real}, indent=2))

    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    names = ["paper"] + [r["split"].replace(", ", "\n") for r in rows]
    axes[0].bar(names, [PAPER["success_rate"]] + [r["success_rate"] for r in rows])
    axes[0].set_ylabel("success prediction [%]")
    axes[0].set_ylim(50, 100)
    axes[1].bar(names, [PAPER["avg_error"]] + [r["avg_error"] for r in rows])
    axes[1].set_ylabel("average cost error (m)")
    fig.suptitle(f"Table I: PCE of {model.name}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "table1.png", dpi=120)
    plt.close(fig)

    cmd = "python experiments/table1_pce.py " + " ".join(argv or sys.argv[1:])
    rel_out = out.relative_to(ROOT) if out.is_relative_to(ROOT) else out
    rel = model.relative_to(ROOT) if model.is_relative_to(ROOT) else model
    lines = [
        "### Table I: Path Cost Estimator",
        "",
        f"`{cmd}` — this 2-core CPU (loaded by other sessions), 2026-12-15; model `{rel}`. "
        "Success prediction = share of test segments whose feasibility (m_hat < threshold) is "
        "predicted right; error = mean |m_hat - m| (m = 0.1 * path length, 20 on failure); "
        "time per prediction: one batched call over the split / one single-segment call.",
        "",
        "| test set | n | feasible share | success prediction | avg error | ms / prediction "
        "batched (numpy / jax) | ms single (numpy / jax) | threshold |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lab = Path(r["labels"])
        lab = lab.relative_to(ROOT) if lab.is_relative_to(ROOT) else lab
        lines.append(
            f"| {r['split']} (`{lab}`) | {r['n']} | "
            f"{r['feasible_share']:.1f}% | {r['success_rate']:.1f}% | {r['avg_error']:.2f} | "
            f"{r['ms_per_prediction']:.5f} / {r['ms_per_prediction_jax']:.5f} | "
            f"{r['ms_single']:.3f} / {r['ms_single_jax']:.3f} | {r['threshold']:g} |"
        )
    lines.append(
        f"| paper | 2,500 | | {PAPER['success_rate']}% | {PAPER['avg_error']} | {PAPER['ms']} | | |"
    )
    if real:
        lines += [
            "",
            "Real planning (baseline, "
            + ("this run" if args.real_n > 0 else f"cached in `{rel_out}/real_planning.json`")
            + "): `experiments/labels_vs_sequencer.py --n "
            f"{real['n_queries']}` planned {real['n_compared']} segment queries with the "
            f"Sequencer (mink IK + OMPL) in {real['seconds']['sequencer']:.1f} s: "
            f"**{real['s_per_query'] * 1e3:.0f} ms per query** (paper: {PAPER['real_s']} s); "
            f"the batched labeller needed {rows[0]['labels_s_per_label'] * 1e3:.0f} ms per label "
            "(its metadata). A PCE prediction is "
            f"{real['s_per_query'] * 1e3 / rows[0]['ms_single']:,.0f} times faster single and "
            f"{real['s_per_query'] * 1e3 / rows[0]['ms_per_prediction']:,.0f} times batched.",
        ]
    for tgt in rows:
        if "unseen" not in tgt["split"]:
            continue
        sr, er = tgt["success_rate"], tgt["avg_error"]
        ms = float(np.nanmin([tgt["ms_per_prediction"], tgt["ms_per_prediction_jax"]]))
        sr_s = "met" if sr >= 95 else f"missed by {95 - sr:.1f} points"
        er_s = "met" if er <= 3 else f"missed by {er - 3:.2f}"
        ms_s = "met" if ms <= 0.001 else f"missed by {ms / 0.001:.1f}x"
        lines += [
            "",
            f"Targets (issue 11) on {tgt['split']}: success >= 95%: {sr:.1f}% ({sr_s}); error "
            f"<= 3.0: {er:.2f} ({er_s}); <= 0.001 ms per batched prediction: {ms:.5f} ms ({ms_s}).",
        ]
    lines += ["", f"![Table I]({rel_out}/table1.png)"]
    write_section("table1", "\n".join(lines), Path(args.results_md))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
