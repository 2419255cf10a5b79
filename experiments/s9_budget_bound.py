"""Session 9: how far past its budget a solve ends on the problems that reach the grasp fallback.

    .venv/bin/python experiments/s9_budget_bound.py --arms BEFORE_TREE AFTER_TREE \\
        --budgets 3 10 --out OUT P1.json P2.json ...
    .venv/bin/python experiments/s9_budget_bound.py --summary OUT/rows.csv

Per problem and budget, each arm (a code tree put first on ``PYTHONPATH``) solves in a fresh
process with an empty ``MJX_REORIENT_CACHE`` (grasps computed cold), the arms alternating which
goes first (``--flip``: the other one first; rows are appended to ``OUT/rows.csv``); ``solve(problem, "anytime", SolverConfig(budget=B))`` runs to its end (no stop at
the first plan). One CSV row per solve: wall time of ``solve`` [s], wall minus budget, status,
verdict, whether the fallback ran or was cut, the 1-min load average at the start. Uses only
APIs that predate session 9, so earlier trees run it too. ``--summary`` prints, per budget and
arm, the median and the largest overrun and each problem's pair.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FIELDS = ["problem", "budget", "arm", "wall_s", "over_s", "status", "verdict", "fallback",
          "load1", "code"]  # fmt: skip
ROOT = Path(__file__).resolve().parents[1]


def one(path: Path, budget: float) -> dict:
    """Solve ``path`` with ``budget`` in this process; the row's measured fields."""
    import mjx_reorient
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig
    from mjx_reorient.world.problem import load_problem

    load1 = Path("/proc/loadavg").read_text().split()[0]
    problem = load_problem(path)
    t = time.perf_counter()
    plan = solve(problem, "anytime", SolverConfig(budget=budget))
    wall = time.perf_counter() - t
    st = plan.stats or {}
    fb = st.get("grasp_fallback") or {}
    state = "" if not fb else "cut" if "cut_s" in fb else "ran" if fb.get("tried") else "not_tried"
    return dict(
        problem=f"{path.parent.parent.name}/{path.stem}",  # the set: novel_dev/problems/x.json
        budget=budget,
        wall_s=round(wall, 3),
        over_s=round(wall - budget, 3),
        status=plan.status,
        verdict=st.get("verdict", ""),
        fallback=state,
        load1=load1,
        code=str(Path(mjx_reorient.__file__).resolve().parents[1]),
    )


def drive(
    arms: list[Path], budgets: list[float], out: Path, problems: list[Path], flip: bool = False
) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows = out / "rows.csv"
    new = not rows.exists()
    i = int(flip)
    for budget in budgets:
        for p in problems:
            order = list(enumerate(arms))
            if i % 2:
                order.reverse()
            i += 1
            for a, tree in order:
                with tempfile.TemporaryDirectory() as cache:
                    env = dict(os.environ, MJX_REORIENT_CACHE=cache, PYTHONPATH=str(tree))
                    cmd = ["nice", "-n", "10", sys.executable, __file__, "--one", str(p),
                           "--budget", str(budget)]  # fmt: skip
                    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
                if res.returncode != 0:
                    print(f"{p.stem} {budget} arm {a}: failed\n{res.stderr[-2000:]}", flush=True)
                    continue
                row = json.loads(res.stdout.strip().splitlines()[-1])
                row["arm"] = ["before", "after"][a] if len(arms) == 2 else str(a)
                with rows.open("a", newline="") as f:
                    w = csv.DictWriter(f, FIELDS)
                    if new:
                        w.writeheader()
                        new = False
                    w.writerow(row)
                print(row["problem"], budget, row["arm"], row["wall_s"], row["over_s"],
                      row["status"], row["verdict"], row["fallback"], flush=True)  # fmt: skip


def summary(path: Path) -> None:
    rows = list(csv.DictReader(path.open()))
    for budget in sorted({float(r["budget"]) for r in rows}):
        sub = [r for r in rows if float(r["budget"]) == budget]
        print(f"budget {budget:g} s")
        for arm in sorted({r["arm"] for r in sub}, reverse=True):
            over = [float(r["over_s"]) for r in sub if r["arm"] == arm]
            late = sum(o > 0 for o in over)
            print(f"  {arm}: over budget median {statistics.median(over):+.3f} s, "
                  f"max {max(over):+.3f} s, {late} of {len(over)} past it")  # fmt: skip
        by: dict = {}
        for r in sub:  # every run of a problem and arm, in the order run
            by.setdefault(r["problem"], {}).setdefault(r["arm"], []).append(r)
        for p, arms in sorted(by.items()):
            cells = [f"{a} " + ", ".join(f"{r['wall_s']} s {r['verdict'] or r['status']} "
                                         f"{r['fallback']}".rstrip() for r in rs)
                     for a, rs in sorted(arms.items(), reverse=True)]  # fmt: skip
            print(f"    {p}: " + " | ".join(cells))
    loads = [float(r["load1"]) for r in rows]
    print(f"load1 at the solves' starts: median {statistics.median(loads):.2f}, "
          f"min {min(loads):.2f}, max {max(loads):.2f}")  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problems", nargs="*", type=Path)
    ap.add_argument("--arms", nargs="+", type=Path)
    ap.add_argument("--budgets", nargs="+", type=float, default=[10.0])
    ap.add_argument("--out", type=Path)
    ap.add_argument("--flip", action="store_true", help="the other arm first on every problem")
    ap.add_argument("--one", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--budget", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--summary", type=Path)
    args = ap.parse_args(argv)
    if args.summary:
        summary(args.summary)
        return 0
    if args.one:
        print(json.dumps(one(args.one, args.budget)))
        return 0
    if not args.arms or not args.out or not args.problems:
        print("s9_budget_bound: give --arms, --out and problems (or --summary)", file=sys.stderr)
        return 2
    drive(args.arms, args.budgets, args.out, args.problems, args.flip)
    return 0


if __name__ == "__main__":
    sys.exit(main())
