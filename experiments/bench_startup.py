"""Start-up of the CLI: process start to first plan on disk, beside the solver's own clock.

For each code version (this checkout, and optionally an older commit extracted with ``git archive``
into a temporary folder and run with the same interpreter through ``PYTHONPATH``) and each solver,
the command ``mjx-reorient solve PROBLEM --out PLAN`` is run ``--repeats`` times in fresh
processes. Measured per run: ``--help`` wall time; process start to the plan file first appearing
on disk (polled every 2 ms); process start to exit; and from the plan file the solver's own
``first_solution_s`` and ``time_s``. "Outside the solver" is first-plan-on-disk minus
``first_solution_s`` (imports, model load, scene build, writing). Medians are reported.

Example::

    .venv/bin/python experiments/bench_startup.py --problem out/p.json --model out/model \\
        --before 9c90542 --repeats 5 --csv experiments/results/startup.csv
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

ROOT = Path(__file__).resolve().parents[1]


# The package is installed in editable mode, whose import hook would win over PYTHONPATH: the
# launcher drops that hook so the code under PYTHONPATH is the one run (same cost for each version).
LAUNCH = (
    "import sys; sys.meta_path[:] = [f for f in sys.meta_path "
    "if not getattr(f, '__module__', '').startswith('__editable__')]; "
    "from mjx_reorient.cli.main import main; sys.argv[0] = 'mjx-reorient'; sys.exit(main())"
)


def _env(code_dir: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(code_dir)
    env.pop("MUJOCO_GL", None)  # as a user's shell would have it
    env.pop("PYOPENGL_PLATFORM", None)
    return env


def run_help(code_dir: Path) -> float:
    t = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", LAUNCH, "--help"],
        env=_env(code_dir),
        cwd=code_dir,  # not this checkout: '' on sys.path would shadow PYTHONPATH
        capture_output=True,
        check=True,
    )
    return time.perf_counter() - t


def run_solve(code_dir: Path, problem: Path, out: Path, solver_args: list[str]) -> dict:
    """One solve in a fresh process; times in [s] from just before the process starts."""
    if out.exists():
        out.unlink()
    cmd = [sys.executable, "-c", LAUNCH, "solve", str(problem), "--out", str(out)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd + solver_args,
        env=_env(code_dir),
        cwd=code_dir,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    first_disk = None
    while proc.poll() is None:
        if first_disk is None and out.exists():
            first_disk = time.perf_counter() - t0
        time.sleep(0.002)
    total = time.perf_counter() - t0
    _, err = proc.communicate()
    if first_disk is None and out.exists():
        first_disk = total
    plan = json.loads(out.read_text()) if out.exists() else {}
    if proc.returncode not in (0, 3):
        raise SystemExit(f"solve failed ({proc.returncode}): {err.decode()[-500:]}")
    first_sol = plan.get("first_solution_s")
    return {
        "status": plan.get("status"),
        "cost": plan.get("cost"),
        "first_on_disk_s": first_disk,
        "process_s": total,
        "solver_first_s": first_sol,
        "solver_time_s": plan.get("time_s"),
        "outside_solver_s": (first_disk - first_sol) if first_sol is not None else None,
    }


def extract(commit: str, dest: Path) -> Path:
    """The tree of ``commit`` (``git archive``), without touching the working tree."""
    data = subprocess.run(
        ["git", "-C", str(ROOT), "archive", commit], capture_output=True, check=True
    ).stdout
    dest.mkdir(parents=True, exist_ok=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=data, check=True)
    return dest


def _median(rows, key):
    vals = [r[key] for r in rows if r.get(key) is not None]
    return statistics.median(vals) if vals else None


def write_csv(path: str, rows: list[dict]) -> None:
    """Write ``rows`` (dicts with the keys of the first) to the CSV file ``path``."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {path}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--problem", required=True)
    ap.add_argument("--model", default=None, help="model folder for the anytime solver")
    ap.add_argument("--before", default=None, help="older commit to measure beside (ES only)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--budget", type=float, default=5.0)
    ap.add_argument("--csv", default=None)
    args = ap.parse_args(argv)
    problem = Path(args.problem).resolve()
    tmp = Path(tempfile.mkdtemp(prefix="bench_startup_"))
    versions = [("current", ROOT)]
    if args.before:
        versions.insert(0, (f"before ({args.before})", extract(args.before, tmp / "before")))
    solvers = [("es", ["--solver", "es", "--budget", str(args.budget)])]
    if args.model:
        solvers.append(
            (
                "anytime",
                ["--solver", "anytime", "--model", str(Path(args.model).resolve())]
                + ["--budget", str(args.budget)],
            )
        )
    combos = [
        (name, code, sname, sargs)
        for name, code in versions
        for sname, sargs in solvers
        if sname == "es" or name == "current"  # older versions have ES only
    ]
    helps = {name: [] for name, _ in versions}
    runs = {(c[0], c[2]): [] for c in combos}
    for i in range(args.repeats):  # interleaved, so a change of machine load hits all alike
        for name, code in versions:
            helps[name].append(run_help(code))
        for name, code, sname, sargs in combos:
            runs[(name, sname)].append(run_solve(code, problem, tmp / f"plan_{i}.json", sargs))
    rows = []
    for name, _, sname, _ in combos:
        rs = runs[(name, sname)]
        row = {"version": name, "solver": sname, "help_s": statistics.median(helps[name])}
        for key in rs[0]:
            row[key] = rs[0][key] if key in ("status", "cost") else _median(rs, key)
        row["repeats"] = args.repeats
        rows.append(row)

        def f(v):
            return f"{v:.2f}" if v is not None else "-"

        print(
            f"{name:>22} {sname:>8}: --help {f(row['help_s'])} s | first plan on disk "
            f"{f(row['first_on_disk_s'])} s (solver's own first solution {f(row['solver_first_s'])}"
            f" s, outside the solver {f(row['outside_solver_s'])} s) | process "
            f"{f(row['process_s'])} s, solver {f(row['solver_time_s'])} s | {row['status']}"
            f" cost {row['cost']}"
        )
    if args.csv:
        write_csv(args.csv, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
