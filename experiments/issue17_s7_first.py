"""Issue 17, session 7: the anytime solver's first plan on one problem, stopped there.

    MJX_REORIENT_CACHE=$(mktemp -d) PYTHONPATH=<tree> .venv/bin/python experiments/issue17_s7_first.py \\
        PROBLEM.json --budget 10 --out rows.csv

Solves with ``solve(problem, "anytime", SolverConfig(budget=...))`` and the default model; the
first plan ends the search (its ``on_improvement`` interrupts the solver, which returns the plan
it has), so a solved problem costs its first plan only and an unsolved one the whole budget or
its verdict. Appends one CSV row: first plan time, status, verdict, reason, the 1-min load
average at the start. Uses only APIs that predate session 7, so earlier trees run it too.
``--summary A.csv B.csv`` pairs two arms' rows by problem (solved counts, verdicts, first plan
medians on the problems both solve, the per-problem ratio B/A).
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import time
from pathlib import Path

FIELDS = [
    "problem",
    "status",
    "first_solution_s",
    "wall_s",
    "verdict",
    "reason",
    "n_sequences",
    "depth",
    "load1",
    "code",
]


class _Stop(KeyboardInterrupt):
    """Raised by ``on_improvement``: the solver catches it and returns its best plan."""


def run(path: Path, budget: float, out: Path) -> None:
    import mjx_reorient
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig
    from mjx_reorient.world.problem import load_problem

    load1 = Path("/proc/loadavg").read_text().split()[0]
    problem = load_problem(path)

    def stop(plan):
        raise _Stop

    t = time.perf_counter()
    plan = solve(problem, "anytime", SolverConfig(budget=budget), on_improvement=stop)
    wall = time.perf_counter() - t
    st = plan.stats or {}
    row = dict(
        problem=path.stem,
        status=plan.status,
        first_solution_s="" if plan.first_solution_s is None else round(plan.first_solution_s, 4),
        wall_s=round(wall, 3),
        verdict=st.get("verdict", ""),
        reason=(plan.reason or "")[:400].replace("\n", " "),
        n_sequences=st.get("n_sequences", ""),
        depth=st.get("depth", ""),
        load1=load1,
        code=str(Path(mjx_reorient.__file__).resolve().parents[1]),
    )
    new = not out.exists()
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("a", newline="") as f:
        w = csv.DictWriter(f, FIELDS)
        if new:
            w.writeheader()
        w.writerow(row)
    print(row["problem"], row["status"], row["first_solution_s"], row["verdict"], flush=True)


def summary(a: Path, b: Path) -> None:
    ra = {r["problem"]: r for r in csv.DictReader(a.open())}
    rb = {r["problem"]: r for r in csv.DictReader(b.open())}
    common = sorted(set(ra) & set(rb))
    for name, rows in ((a, ra), (b, rb)):
        solved = [p for p in common if rows[p]["status"] == "solved"]
        verdicts: dict[str, int] = {}
        for p in common:
            if rows[p]["status"] != "solved":
                verdicts[rows[p]["verdict"]] = verdicts.get(rows[p]["verdict"], 0) + 1
        print(f"{name}: solved {len(solved)}/{len(common)}, no plan by verdict {verdicts}")
    both = [p for p in common if ra[p]["status"] == rb[p]["status"] == "solved"]
    fa = [float(ra[p]["first_solution_s"]) for p in both]
    fb = [float(rb[p]["first_solution_s"]) for p in both]
    if both:
        ratio = [y / x for x, y in zip(fa, fb, strict=True)]
        q = statistics.quantiles
        print(
            f"first plan on the {len(both)} both solve: median {statistics.median(fa):.3f} / "
            f"{statistics.median(fb):.3f} s, p90 {q(fa, n=10)[-1]:.3f} / {q(fb, n=10)[-1]:.3f} s, "
            f"per-problem ratio median {statistics.median(ratio):.3f}, "
            f"{sum(r < 1 for r in ratio)} of {len(ratio)} faster"
        )
    for p in common:
        if ra[p]["status"] != rb[p]["status"] or ra[p]["verdict"] != rb[p]["verdict"]:
            print(
                f"  {p}: {ra[p]['status']} {ra[p]['verdict']} -> {rb[p]['status']} {rb[p]['verdict']}"
            )
    loads = [float(r["load1"]) for r in [*ra.values(), *rb.values()]]
    print(
        f"load1 at the runs' starts: median {statistics.median(loads):.2f}, "
        f"min {min(loads):.2f}, max {max(loads):.2f}"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem", nargs="?", type=Path)
    ap.add_argument("--budget", type=float, default=10.0)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--summary", nargs=2, type=Path, metavar=("A", "B"))
    args = ap.parse_args(argv)
    if args.summary:
        summary(*args.summary)
        return 0
    if args.problem is None or args.out is None:
        print("issue17_s7_first: give PROBLEM and --out (or --summary A B)", file=sys.stderr)
        return 2
    run(args.problem, args.budget, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
