"""Check and execute in MuJoCo physics every solved plan of a folder (for example an ablation's).

    .venv/bin/python experiments/execute_plans.py experiments/results/X/plans --glob "*.anytime.plan.json" \\
        --out experiments/results/X/physics.csv

The timed runs (experiments/ablation.py) keep their plans; this replays them afterwards, so the
physics does not share the CPU with the timed solves. One CSV row per plan: status, ``check``'s
verdict, physics success and the first failure (the events of issue17_eval.py). Rows already in
``--out`` are kept (the run resumes). Prints the counts: solved, valid, succeeded, failures by kind.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from issue17_eval import _events  # noqa: E402  (one home for the failure events)

FIELDS = ["plan", "status", "check_ok", "check_error", "exec_success", "exec_first", "exec_events"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("plans", type=Path, help="folder of *.plan.json files")
    ap.add_argument("--glob", default="*.plan.json")
    ap.add_argument("--out", type=Path, required=True, help="CSV to write (resumed if present)")
    args = ap.parse_args(argv)
    files = sorted(args.plans.glob(args.glob))
    if not files:
        print(f"execute_plans: error: no {args.glob} in {args.plans}", file=sys.stderr)
        return 2
    from mjx_reorient.errors import InvalidPlan
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.motion.execution import ExecConfig, execute_plan
    from mjx_reorient.motion.plan import load_plan

    rows = []
    if args.out.is_file():
        with args.out.open() as f:
            rows = list(csv.DictReader(f))
    done = {r["plan"] for r in rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("a", newline="") as f:
        w = csv.DictWriter(f, FIELDS)
        if not done:
            w.writeheader()
        for pf in files:
            if pf.name in done:
                continue
            try:
                plan, problem = load_plan(pf)
            except InvalidPlan as e:  # one line, not a traceback; the rows so far are kept
                msg = str(e) if str(pf) in str(e) else f"{pf}: {e}"
                print(f"execute_plans: error: {msg}", file=sys.stderr)
                return 2
            row = {"plan": pf.name, "status": plan.status}
            if plan.status == "solved":
                rep = check_plan(plan, problem)
                row.update(check_ok=rep.ok, check_error="; ".join(rep.errors)[:200])
                res = execute_plan(plan, problem, ExecConfig())
                ev = _events(res)
                row.update(
                    exec_success=res.success,
                    exec_first=ev[0][1] if ev else "",
                    exec_events=" ".join(f"{r}@{t:.2f}" for t, r in ev)[:300],
                )
            w.writerow(row)
            f.flush()
            rows.append({k: str(v) for k, v in row.items()})
    solved = [r for r in rows if r["status"] == "solved"]
    valid = [r for r in solved if r.get("check_ok") == "True"]
    ok = [r for r in valid if r.get("exec_success") == "True"]
    fails = Counter(r.get("exec_first") or "?" for r in valid if r.get("exec_success") != "True")
    print(
        f"{len(rows)} plans: {len(solved)} solved, {len(valid)} pass check, {len(ok)} succeed in "
        f"physics ({100.0 * len(ok) / max(1, len(valid)):.1f}% of valid); failures: {dict(fails)}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
