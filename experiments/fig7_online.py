"""The paper's Fig. 7 (online planning): reciprocal of the cost over planning time, all solvers.

    .venv/bin/python experiments/fig7_online.py experiments/results/2026-12-15/table2 \\
        --out experiments/results/2026-12-15/fig7

Reads the per-case results that ``table2_single.py`` cached (``<dir>/cases/*.json``; each holds
the plan's ``anytime`` trace, ``[[t_s, cost], ...]`` with ``t_s`` on the solver's own clock). Per
case and solver the curve is ``1 / cost`` of the best plan found by time ``t`` (0 before the first
plan, i.e. cost +inf; ES counts from when it returns its plan, see ``RETURNS_AT_END``; only plans
that passed ``check_plan`` count, a case whose plan failed the check stays at 0); the figure shows
the mean and the standard deviation over the cases at each ``t`` of a log-spaced grid up to the
largest budget (a solver that stopped early keeps its final plan). ``cost`` is the paper's ``10 *
sum m``; the plotted value is ``1000 / cost``. Writes ``<out>/fig7.csv`` (t_s, solver, mean, std,
n_cases, share_solved), ``<out>/fig7.png`` and the ``fig7`` section of ``RESULTS.md``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
ROOT = HERE.parent

from table2_single import LABEL, SOLVERS, write_section  # noqa: E402

SCALE = 1000.0
RETURNS_AT_END = ("es",)
"""Solvers that hand over their plan only when they return (ES writes ``--out`` once, at the end;
its trace's earlier times are when it found plans internally): their curve starts at their end."""


def curves(rows: list[dict], grid: np.ndarray) -> dict:
    """solver -> (n_cases, len(grid)) array of ``SCALE / best cost so far`` (0 before any)."""
    out = {}
    for s in SOLVERS:
        rs = [r for r in rows if r["solver"] == s]
        if not rs:
            continue
        m = np.zeros((len(rs), len(grid)))
        for i, r in enumerate(rs):
            if not r["success"]:
                continue
            best = np.inf
            trace = r["anytime"]
            if s in RETURNS_AT_END:  # its plan reaches the user when it returns, not before
                trace = [[r["solver_time_s"], r["cost"]]]
            for t, c in sorted(trace):
                best = min(best, c)
                m[i, grid >= t] = SCALE / best
        out[s] = m
    return out


def load_rows(dirs: list[str]) -> list[dict]:
    rows = []
    for d in dirs:
        for f in sorted((Path(d) / "cases").glob("*.json")):
            r = json.loads(f.read_text())
            r["set"] = Path(d).name
            rows.append(r)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="+", help="table2_single.py output folders (one curve set each)")
    ap.add_argument("--out", default="experiments/results/2026-12-15/fig7")
    ap.add_argument("--t-min", type=float, default=0.1)
    ap.add_argument("--results-md", default=str(ROOT / "RESULTS.md"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sets = {Path(d).name: load_rows([d]) for d in args.dirs}
    sets = {k: v for k, v in sets.items() if v}
    if not sets:
        print("no cached cases yet")
        return 0
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(sets), figsize=(5.2 * len(sets), 3.8), squeeze=False)
    table = []
    md = [
        "### Fig. 7: online planning",
        "",
        "`python experiments/fig7_online.py " + " ".join(argv or sys.argv[1:]) + "` — from the "
        "cached runs of Table II (same machine and date); y = 1000 / cost of the best checked plan "
        "found so far (0 before the first), mean ± std over the cases; the solver's own clock; ES "
        "only hands its plan over when it returns (it writes `--out` once), so its curve starts "
        "there (the times it found plans internally are in Table II's first-plan column).",
        "",
        "![Fig. 7](experiments/results/2026-12-15/fig7/fig7.png)",
        "",
        "| set | solver | cases | mean y at 0.5 s | at 1 s | at 2 s | at 5 s | at 10 s | at end |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for ax, (name, rows) in zip(axes[0], sets.items(), strict=False):
        t_max = max(r["budget_s"] for r in rows) * 1.05
        grid = np.geomspace(args.t_min, t_max, 300)
        cs = curves(rows, grid)
        for s, m in cs.items():
            mu, sd = m.mean(0), m.std(0)
            ax.plot(grid, mu, label=f"{LABEL[s]} (n={len(m)})")
            ax.fill_between(grid, np.maximum(mu - sd, 0), mu + sd, alpha=0.2)
            for j, t in enumerate(grid):
                table.append(
                    {
                        "set": name,
                        "t_s": float(t),
                        "solver": s,
                        "mean": float(mu[j]),
                        "std": float(sd[j]),
                        "n_cases": len(m),
                        "share_solved": float((m[:, j] > 0).mean()),
                    }
                )
            at = [
                float(m[:, np.searchsorted(grid, t)].mean()) if t < t_max else np.nan
                for t in (0.5, 1, 2, 5, 10)
            ]
            md.append(
                f"| {name} | {LABEL[s]} | {len(m)} | "
                + " | ".join("n/a" if np.isnan(a) else f"{a:.2f}" for a in at)
                + f" | {mu[-1]:.2f} ± {sd[-1]:.2f} |"
            )
        ax.set_xscale("log")
        ax.set_xlabel("planning time [s] (solver clock)")
        ax.set_ylabel("1000 / cost (mean ± std)")
        ax.set_title(name, fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle("Fig. 7: reciprocal of the cost over planning time", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "fig7.png", dpi=120)
    plt.close(fig)
    with (out / "fig7.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    md += [
        "",
        "The paper (Sec. V, Fig. 7): ours outperforms the baselines in planning time; ES reaches "
        "the optimal solution but takes the longest; ours gets a sub-optimal solution in a short "
        "time and improves it; ESCE improves more slowly early on.",
    ]
    write_section("fig7", "\n".join(md), Path(args.results_md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
