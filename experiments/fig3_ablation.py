"""The paper's Fig. 3 ablation: the RPP with PCE pre-training versus without (real rewards only).

    python experiments/fig3_ablation.py runs/NAME --episodes 24 --out out/fig3

* **with PCE**: the run folder ``runs/NAME`` of ``mjx-reorient train`` (stage II: DQN on PCE pseudo
  rewards, then stage III: real planning and execution); its ``logs/rpp`` and ``logs/refine``
  curves are read back and put on one wall-clock axis (stage III starts where stage II ended).
* **without PCE**: the same network, config and episode pool, trained from fresh weights by stage
  III alone (``refine(cfg, pce=None, rpp_params=None)``: real rewards from the first episode,
  grasp pairs tried in quality order, no PCE anywhere), into ``<out>/no_pce``.

Both curves are the reward of the episodes as trained (epsilon-greedy), against training wall time
in [s] (the pool of precomputed problems is shared and built before either arm starts, so its time
counts in neither). Writes ``<out>/fig3.csv`` (arm, stage, step, wall_s, reward) and
``<out>/fig3.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np


def _curve(path: Path, arm: str, stage: str, offset: float) -> list[dict]:
    from mjx_reorient.learn.run import read_metrics

    return [
        {
            "arm": arm,
            "stage": stage,
            "step": int(r["step"]),
            "wall_s": r["wall_s"] + offset,
            "reward": r["reward"],
        }
        for r in read_metrics(path)
        if np.isfinite(r.get("reward", np.nan))
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", help="a training run folder with stages II and III done")
    ap.add_argument("--episodes", type=int, default=24, help="stage III episodes of the no-PCE arm")
    ap.add_argument("--out", default="out/fig3")
    ap.add_argument("--plot-only", action="store_true", help="reuse <out>/no_pce's logs")
    args = ap.parse_args()
    from mjx_reorient.learn.config import TrainConfig
    from mjx_reorient.learn.run import RunContext

    run_dir = Path(args.run_dir)
    cfg = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text()))
    out = Path(args.out).absolute()
    if not args.plot_only:
        from mjx_reorient.learn import refine

        cfg_b = replace(cfg, refine=replace(cfg.refine, episodes=args.episodes))
        ctx = RunContext(out / "no_pce", show_progress=False)
        refine.refine(cfg_b, None, None, ctx)
        ctx.close()
    a2 = _curve(run_dir / "logs/rpp/metrics.csv", "with_pce", "II (PCE rewards)", 0.0)
    t2 = a2[-1]["wall_s"] if a2 else 0.0
    a3 = _curve(run_dir / "logs/refine/metrics.csv", "with_pce", "III (real)", t2)
    b3 = _curve(out / "no_pce/logs/refine/metrics.csv", "no_pce", "III (real)", 0.0)
    rows = a2 + a3 + b3
    out.mkdir(parents=True, exist_ok=True)
    with (out / "fig3.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["arm", "stage", "step", "wall_s", "reward"])
        w.writeheader()
        w.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for pts, style, label in (
        (a2, "C0--", "with PCE: stage II (PCE pseudo rewards)"),
        (a3, "C0-o", "with PCE: stage III (real rewards)"),
        (b3, "C3-s", "without PCE: real rewards from the start"),
    ):
        if pts:
            ax.plot(
                [p["wall_s"] for p in pts],
                [p["reward"] for p in pts],
                style,
                ms=3,
                lw=1.2,
                label=label,
            )
    ax.set_xlabel("training wall time [s]")
    ax.set_ylabel("episode reward")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Fig. 3 ablation: RPP with / without PCE pre-training", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "fig3.png", dpi=110)
    summary = {
        arm: {
            "wall_s": max((p["wall_s"] for p in pts), default=0.0),
            "real_reward_mean": float(np.mean([p["reward"] for p in pts])) if pts else None,
            "real_reward_last_half": (
                float(np.mean([p["reward"] for p in pts[len(pts) // 2 :]])) if pts else None
            ),
            "n": len(pts),
        }
        for arm, pts in (("with_pce_stage3", a3), ("no_pce", b3))
    }
    (out / "fig3.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
