"""The paper's Fig. 3 (training reward over wall time, with and without PCE), from training logs.

    .venv/bin/python experiments/fig3_training.py --run runs/rpp_small --no-pce out/fig3/no_pce \\
        --out experiments/results/2026-12-15/fig3

A thin driver of ``experiments/fig3_ablation.py`` (the RPP engineer's ablation, which owns the
curves and the plot): the "with PCE" arm is the run folder's ``logs/rpp`` (stage II, PCE pseudo
rewards) and ``logs/refine`` (stage III, real rewards) CSV logs; the "without PCE" arm is the
``logs/refine/metrics.csv`` of an earlier no-PCE run (``--no-pce DIR``, e.g. the ``no_pce`` folder
``fig3_ablation.py`` trained), copied into ``<out>/no_pce`` so the figure is rebuilt from logs
only, or trained afresh with ``--episodes N`` (stage III from fresh weights; minutes on this CPU).
Writes ``<out>/fig3.csv``, ``<out>/fig3.png``, ``<out>/fig3.json`` and the ``fig3`` section of
``RESULTS.md``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
ROOT = HERE.parent

from table2_single import write_section  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", default="runs/rpp_small", help="training run with stages II and III")
    ap.add_argument("--no-pce", default="out/fig3/no_pce", help="folder of a no-PCE run's logs")
    ap.add_argument("--episodes", type=int, default=0, help=">0: train the no-PCE arm afresh")
    ap.add_argument("--out", default="experiments/results/2026-12-15/fig3")
    ap.add_argument("--results-md", default=str(ROOT / "RESULTS.md"))
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    run = Path(args.run).resolve()
    for sub in ("logs/rpp/metrics.csv", "logs/refine/metrics.csv", "config.json"):
        if not (run / sub).exists():
            raise SystemExit(f"{run}: no {sub} (a run of `mjx-reorient train` with stages II+III)")
    cmd = [sys.executable, str(HERE / "fig3_ablation.py"), str(run), "--out", str(out)]
    if args.episodes > 0:
        cmd += ["--episodes", str(args.episodes)]
    else:
        src = Path(args.no_pce) / "logs/refine/metrics.csv"
        if not src.exists():
            raise SystemExit(f"{src}: missing; pass --episodes N to train the no-PCE arm")
        dst = out / "no_pce/logs/refine/metrics.csv"
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.resolve() != dst.resolve():
            shutil.copyfile(src, dst)
        cmd += ["--plot-only"]
    subprocess.run(cmd, check=True, cwd=ROOT)
    s = json.loads((out / "fig3.json").read_text())
    w, n = s["with_pce_stage3"], s["no_pce"]
    rel = out.relative_to(ROOT) if out.is_relative_to(ROOT) else out
    runrel = run.relative_to(ROOT) if run.is_relative_to(ROOT) else run
    md = [
        "### Fig. 3: training reward over wall time, with and without PCE",
        "",
        "`python experiments/fig3_training.py " + " ".join(argv or sys.argv[1:]) + "` (plots "
        f"`experiments/fig3_ablation.py`'s curves from the CSV logs of `{runrel}` and of its no-PCE "
        "arm) — this 2-core CPU, 2026-12-15. Reward `5 + success - cost/20` per episode as "
        "trained (epsilon-greedy).",
        "",
        f"![Fig. 3]({rel}/fig3.png)",
        "",
        "| arm | episodes with real rewards | wall time [s] | mean real reward | mean, last half |",
        "|---|---|---|---|---|",
        f"| with PCE (stage III after stage II) | {w['n']} | {w['wall_s']:.0f} (incl. stage II) | "
        f"{w['real_reward_mean']:.2f} | {w['real_reward_last_half']:.2f} |",
        f"| without PCE (real rewards from the start) | {n['n']} | {n['wall_s']:.0f} | "
        f"{n['real_reward_mean']:.2f} | {n['real_reward_last_half']:.2f} |",
        "",
        "Paper (Fig. 3, 40,000 s of training): with PCE the reward rises much faster; without PCE "
        "it reaches a similar level only after much more time. Here: a small run (tens of real "
        "episodes, minutes, not hours), so the comparison shows the ordering, not the size; "
        "per-episode rewards of a dozen episodes are noisy.",
    ]
    write_section("fig3", "\n".join(md), Path(args.results_md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
