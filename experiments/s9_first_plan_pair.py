"""Issue 17 item 5, session 9: the first-plan time of two code trees, paired per problem.

    nice -n 10 .venv/bin/python experiments/s9_first_plan_pair.py --arms BEFORE_TREE AFTER_TREE \\
        --coacd-cache DIR --out rows.csv PROBLEM.json ...

Each (problem, tree) is one fresh process with a cold grasp cache (``bench_first_plan.run_one``:
only the convex decompositions are shared, from ``--coacd-cache``), the anytime solver with
``models/default`` stopping at its first plan; the two trees run one after the other per
problem, in alternating order, so that load changes hit both alike. Prints the medians and the
per-problem ratio median over the problems both solve.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_first_plan import run_one  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("problems", type=Path, nargs="+")
    ap.add_argument("--arms", type=Path, nargs=2, required=True, metavar=("BEFORE", "AFTER"))
    ap.add_argument("--coacd-cache", type=Path, default=None)
    ap.add_argument("--model", default=str(HERE.parent / "models" / "default"))
    ap.add_argument("--budget", type=float, default=10.0)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    rows = []
    for k, p in enumerate(args.problems):
        order = (0, 1) if k % 2 == 0 else (1, 0)
        row = {"problem": p.stem}
        for a in order:
            r = run_one(
                args.arms[a].resolve(),
                p.resolve(),
                "anytime",
                args.model,
                args.budget,
                None if args.coacd_cache is None else args.coacd_cache.resolve(),
                True,
            )
            tag = ("before", "after")[a]
            row[f"{tag}_status"] = r.get("status")
            row[f"{tag}_first_s"] = r.get("first_solution_s")
        rows.append(row)
        print(row, flush=True)
    with args.out.open("w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    both = [r for r in rows if r["before_first_s"] and r["after_first_s"]]
    fb = [float(r["before_first_s"]) for r in both]
    fa = [float(r["after_first_s"]) for r in both]
    print(
        f"{len(both)} solved by both: first plan median before {statistics.median(fb):.3f} s, "
        f"after {statistics.median(fa):.3f} s; per-problem ratio median "
        f"{statistics.median(a / b for a, b in zip(fa, fb, strict=True)):.3f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
