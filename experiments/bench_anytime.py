"""Anytime vs ESCE vs ES on a few sampled problems: time to the first plan and cost.

Each (problem, solver) runs in a fresh ``mjx-reorient solve`` process (so no solver profits from
another's in-process grasp cache), one at a time. Per run: the solver's own time to its first
feasible plan (``first_solution_s``), process start to that plan on disk, the final cost and the
solver's time. Problems come from ``mjx-reorient sample-problem --seed S`` (library objects with a
usable grasp at the start and the goal, 5 clutter items).

Example::

    .venv/bin/python experiments/bench_anytime.py --model runs/pce_r6_mse/model --seeds 1 2 3 \\
        --budget 30 --csv experiments/results/issue12_solvers.csv
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

from bench_startup import ROOT, run_solve, write_csv


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--budget", type=float, default=30.0)
    ap.add_argument("--solvers", nargs="+", default=["anytime", "esce", "es"])
    ap.add_argument("--out", default="out/bench_anytime")
    ap.add_argument("--csv", default=None)
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    model = str(Path(args.model).resolve())
    rows = []
    for seed in args.seeds:
        pf = out / f"p{seed}.json"
        if not pf.exists():
            subprocess.run(
                [sys.executable, "-m", "mjx_reorient.cli.main", "sample-problem"]
                + ["--seed", str(seed), "--out", str(pf)],
                check=True,
                cwd=ROOT,
            )
        for solver in args.solvers:
            sargs = ["--solver", solver, "--budget", str(args.budget)]
            if solver != "es":
                sargs += ["--model", model]
            r = run_solve(ROOT, pf, out / f"p{seed}_{solver}.plan.json", sargs)
            r.update(seed=seed, solver=solver)
            rows.append(r)
            print(
                f"seed {seed} {solver:>8}: {r['status']}, cost {r['cost']}, first solution "
                f"{r['solver_first_s']} s (on disk {r['first_on_disk_s']:.2f} s), solver "
                f"{r['solver_time_s']:.1f} s"
            )
    es = {r["seed"]: r for r in rows if r["solver"] == "es"}
    for solver in args.solvers:
        rs = [r for r in rows if r["solver"] == solver]
        ok = [r for r in rs if r["status"] == "solved"]
        firsts = [r["solver_first_s"] for r in ok]
        disk = [r["first_on_disk_s"] for r in ok]
        ratio = [
            r["cost"] / es[r["seed"]]["cost"]
            for r in ok
            if r["seed"] in es and es[r["seed"]]["status"] == "solved"
        ]
        print(
            f"{solver:>8}: solved {len(ok)}/{len(rs)}; median first solution "
            f"{statistics.median(firsts) if firsts else float('nan'):.2f} s (process start to "
            f"disk {statistics.median(disk) if disk else float('nan'):.2f} s); median cost / ES "
            f"{statistics.median(ratio) if ratio else float('nan'):.3f} over {len(ratio)}"
        )
    if args.csv:
        write_csv(args.csv, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
