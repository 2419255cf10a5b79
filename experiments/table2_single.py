"""The paper's Table II (single-time planning): ES vs ESCE vs ours (anytime) on held-out objects.

    .venv/bin/python experiments/table2_single.py --model models/default \\
        --out experiments/results/2026-12-15/table2

Protocol (the paper's, Sec. V-B): one test case for each of the 10 library objects held out of
training (``world.library.HELDOUT_OBJECTS``), each in a scene with ``--clutter`` (>= 5) clutter
items, drawn by ``motion.problems.sample_graspable_problem(seed, object_name=...)`` (a usable grasp
at the start and the goal). Where possible the case needs a reorientation: up to
``--screen-tries`` sub-seeds are drawn per object and the first whose direct pick-and-place fails
(ES over the goal alone, ``--screen-budget`` s; ``cli.view._direct_fails``, the demo's screen) is
kept, else the first one (its row says ``needs_reorientation = False``).

Each (case, solver) runs in a fresh ``mjx-reorient solve`` process (``bench_startup.run_solve``:
process start to first plan on disk is timed beside the solver's own clock), one at a time, ES
with ``--budget-es`` seconds and ESCE / anytime with ``--budget`` seconds. Every solved plan is
checked by ``motion.check.check_plan``; only plans that pass count as successes. Results are cached
per case and solver (``<out>/cases/<case>_<solver>.json``): a rerun continues where it stopped.

Writes ``<out>/table2.csv`` (one row per case and solver), ``<out>/table2.png`` and the section
``table2`` (or ``--section``) of ``RESULTS.md``. ``--problems-dir DIR`` runs the same on the
problem files of DIR instead (``experiments/user_meshes.py`` writes such a folder).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shlex
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
ROOT = HERE.parent

from bench_startup import run_solve  # noqa: E402

SOLVERS = ("anytime", "esce", "es")
PAPER = {  # Table II of the paper: success [%], time [s], cost (10 * sum m)
    "es": (100.0, 155.0, 96.0),
    "esce": (80.0, 17.6, 153.0),
    "anytime": (90.0, 2.27, 132.0),
}
LABEL = {"es": "ES", "esce": "ESCE", "anytime": "ours (anytime)"}


# ----------------------------------------------------------------------------- RESULTS.md
def write_section(name: str, body: str, path: Path = ROOT / "RESULTS.md") -> Path:
    """(Re)write the text between ``<!-- name:begin -->`` and ``<!-- name:end -->`` of ``path``
    (appended at the end when the markers are missing)."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    text = path.read_text() if path.exists() else "# Results\n"
    block = f"{begin}\n{body.rstrip()}\n{end}"
    if begin in text and end in text:
        a, b = text.index(begin), text.index(end) + len(end)
        text = text[:a] + block + text[b:]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    path.write_text(text)
    return path


def model_dir(arg: str | None) -> Path:
    """``--model``, else ``models/default/``, else the newest ``runs/*/model/``."""
    if arg:
        return Path(arg).resolve()
    if (ROOT / "models/default/model.json").exists():
        return ROOT / "models/default"
    runs = sorted(ROOT.glob("runs/*/model/model.json"), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise SystemExit("no model: pass --model (no models/default/ nor runs/*/model/)")
    return runs[-1].parent


# ----------------------------------------------------------------------------- problems
def library_cases(out: Path, n: int, seed: int, clutter: int, tries: int, budget: float) -> list:
    """The Table II cases: (case id, problem file, needs_reorientation, screen note)."""
    from mjx_reorient.cli.view import _direct_fails
    from mjx_reorient.errors import InvalidProblem
    from mjx_reorient.motion.problems import GraspableConfig, sample_graspable_problem
    from mjx_reorient.world.library import HELDOUT_OBJECTS
    from mjx_reorient.world.problem import SampleConfig, save_problem

    cfg = GraspableConfig(sample=SampleConfig(n_clutter=clutter))
    cases = []
    for i, name in enumerate(HELDOUT_OBJECTS[:n]):
        pf, meta = out / "problems" / f"{name}.json", out / "problems" / f"{name}.screen.json"
        if not (pf.exists() and meta.exists()):
            first = None
            chosen = None
            for k in range(tries):
                try:
                    p = sample_graspable_problem(1000 * seed + 10 * i + k, cfg, object_name=name)
                except InvalidProblem as e:
                    print(f"{name}: sub-seed {k}: {e}", flush=True)
                    continue
                needs, why = _direct_fails(p, budget)
                print(f"{name}: try {k}: {why}", flush=True)
                if first is None:
                    first = (p, False, why)
                if needs:
                    chosen = (p, True, why)
                    break
            chosen = chosen or first
            if chosen is None:
                print(f"{name}: no graspable problem; case skipped", flush=True)
                continue
            save_problem(chosen[0], pf)
            meta.write_text(json.dumps({"needs_reorientation": chosen[1], "screen": chosen[2]}))
        m = json.loads(meta.read_text())
        cases.append((name, pf, m["needs_reorientation"], m["screen"]))
    return cases


def folder_cases(folder: Path) -> list:
    cases = []
    for pf in sorted(folder.glob("*.json")):
        if pf.name.endswith(".screen.json"):
            continue
        meta = pf.with_suffix(".screen.json")
        m = json.loads(meta.read_text()) if meta.exists() else {}
        cases.append((pf.stem, pf, m.get("needs_reorientation"), m.get("screen", "")))
    return cases


# ----------------------------------------------------------------------------- runs
def run_case(case, solver: str, budget: float, model: Path, out: Path) -> dict:
    """One solve + check, cached in ``<out>/cases/<case>_<solver>.json``."""
    name, pf, needs, _ = case
    cache = out / "cases" / f"{name}_{solver}.json"
    if cache.exists():
        return json.loads(cache.read_text())
    cache.parent.mkdir(parents=True, exist_ok=True)
    plan_path = out / "plans" / f"{name}_{solver}.plan.json"
    plan_path.parent.mkdir(parents=True, exist_ok=True)
    sargs = ["--solver", solver, "--budget", str(budget), "--candidates", "paper"]
    if solver != "es":
        sargs += ["--model", str(model)]
    r = run_solve(ROOT, pf.resolve(), plan_path.resolve(), sargs)
    plan = json.loads(plan_path.read_text()) if plan_path.exists() else {}
    check_ok, check_err, check_s, scene_note = None, "", None, ""
    if r["status"] == "solved":
        from mjx_reorient.errors import InvalidPlan
        from mjx_reorient.motion.check import check_plan
        from mjx_reorient.motion.plan import Plan, load_plan_scene
        from mjx_reorient.world.problem import load_problem

        t = time.perf_counter()
        try:
            p, prob, scene = load_plan_scene(plan_path)
        except InvalidPlan as e:
            # The plan's saved MJCF is compared with a rebuilt scene at 1e-5; mesh objects'
            # geom_quat can differ by ~2e-5 there. Check against the problem's own scene.
            if "does not match problem file" not in str(e):
                raise
            scene_note = str(e).rsplit(": ", 1)[-1]
            prob = load_problem(pf)
            p, scene = Plan.from_dict(json.loads(plan_path.read_text())), None
        rep = check_plan(p, prob, scene=scene)
        check_ok, check_s = bool(rep.ok), time.perf_counter() - t
        check_err = "; ".join(rep.errors[:2])
    row = {
        "case": name,
        "solver": solver,
        "budget_s": budget,
        "needs_reorientation": needs,
        "status": r["status"],
        "check_ok": check_ok,
        "check_error": check_err,
        "success": bool(r["status"] == "solved" and check_ok),
        "cost": r["cost"],
        "n_reorientations": len(plan.get("reorientation_poses") or []),
        "first_solution_s": r["solver_first_s"],
        "first_on_disk_s": r["first_on_disk_s"] if r["status"] == "solved" else None,
        "solver_time_s": r["solver_time_s"],
        "process_s": r["process_s"],
        "check_s": check_s,
        "scene_file_note": scene_note,
        "setup_s": (plan.get("stats") or {}).get("setup_s"),
        "depth": (plan.get("stats") or {}).get("depth"),
        "anytime": plan.get("anytime") or [],
        "reason": plan.get("reason", ""),
    }
    cache.write_text(json.dumps(row))
    return row


def _med(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else math.nan


def summarize(rows: list[dict]) -> dict:
    """Per solver: success, median first-plan / total time, cost and cost over ES's."""
    es = {r["case"]: r for r in rows if r["solver"] == "es" and r["success"]}
    out = {}
    for s in SOLVERS:
        rs = [r for r in rows if r["solver"] == s]
        if not rs:
            continue
        ok = [r for r in rs if r["success"]]
        ratios = [r["cost"] / es[r["case"]]["cost"] for r in ok if r["case"] in es]
        out[s] = {
            "n": len(rs),
            "n_success": len(ok),
            "n_check_failed": sum(1 for r in rs if r["status"] == "solved" and not r["check_ok"]),
            "success_pct": 100.0 * len(ok) / len(rs),
            "first_s": _med([r["first_solution_s"] for r in ok]),
            "first_disk_s": _med([r["first_on_disk_s"] for r in ok]),
            "setup_s": _med([r.get("setup_s") for r in rs]),
            "max_over_budget": max(r["solver_time_s"] / r["budget_s"] for r in rs),
            "ok_vs_es": sum(1 for r in ok if r["case"] in es),
            "n_es": len(es),
            "total_s": _med([r["solver_time_s"] for r in rs]),
            "cost_median": _med([r["cost"] for r in ok]),
            "cost_mean": statistics.fmean([r["cost"] for r in ok]) if ok else math.nan,
            "cost_vs_es_median": _med(ratios),
            "cost_vs_es_mean": statistics.fmean(ratios) if ratios else math.nan,
            "n_vs_es": len(ratios),
            "n_reorient": sum(1 for r in ok if r["n_reorientations"] > 0),
        }
    return out


def _f(x, fmt="{:.2f}"):
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else fmt.format(x)


def markdown(
    summary: dict, rows: list[dict], title: str, cmd: str, model: Path, paper: bool, png: str = ""
):
    n_cases = len({r["case"] for r in rows})
    flags = dict((r["case"], r["needs_reorientation"]) for r in rows)
    needs = sum(1 for v in flags.values() if v)
    screened = (
        f"{needs} screened as needing a reorientation"
        if any(v is not None for v in flags.values())
        else "not screened for needing a reorientation; see the last column"
    )
    lines = [
        f"### {title}",
        "",
        f"`{cmd}` — this 2-core CPU, shared with other jobs (load average "
        f"{os.getloadavg()[0]:.0f} when tabulated; rows are cached per case and solver and may "
        "come from earlier runs), 2026-12-15; model "
        f"`{model.relative_to(ROOT) if model.is_relative_to(ROOT) else model}`. {n_cases} cases "
        f"({screened}); budgets per case: "
        + ", ".join(
            f"{LABEL[s]} {b:g} s" for s, b in sorted({(r["solver"], r["budget_s"]) for r in rows})
        )
        + ". Success = solved "
        "**and** passes `check_plan`. Times: medians over the successes; total = the solver's "
        "own clock (median over all cases); setup = the solver's grasp table and scene set-up "
        "before its search (plan stats, median over all cases); cost = 10 * sum m (median over successes); cost / ES "
        "= median of per-case ratios over cases both solved.",
        "",
        "| solver | success | success on cases ES solved | first plan (solver) | of it: setup "
        "| first plan on disk (process) | total (max / budget) | cost | cost / ES | solved with reorientation "
        "| paper: success / time / cost |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s, v in summary.items():
        p = PAPER[s] if paper else None
        lines.append(
            f"| {LABEL[s]} | {v['n_success']}/{v['n']} ({v['success_pct']:.0f}%)"
            f"{' [' + str(v['n_check_failed']) + ' failed check]' if v['n_check_failed'] else ''}"
            f" | {v['ok_vs_es']}/{v['n_es']} | {_f(v['first_s'])} s | {_f(v['setup_s'])} s"
            f" | {_f(v['first_disk_s'])} s | {_f(v['total_s'], '{:.1f}')} s ({v['max_over_budget']:.2f})"
            f" | {_f(v['cost_median'], '{:.0f}')} | {_f(v['cost_vs_es_median'], '{:.3f}')} "
            f"(n={v['n_vs_es']}) | {v['n_reorient']} | "
            + (f"{p[0]:.0f}% / {p[1]} s / {p[2]:.0f} |" if p else "— |")
        )
    if png:
        lines += ["", f"![{title}]({png})"]
    return "\n".join(lines)


def plot(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    cases = sorted({r["case"] for r in rows})
    for j, s in enumerate(SOLVERS):
        rs = {r["case"]: r for r in rows if r["solver"] == s}
        xs = [i + 0.27 * (j - 1) for i in range(len(cases))]
        t = [rs[c]["first_solution_s"] if c in rs and rs[c]["success"] else 0 for c in cases]
        c_ = [rs[c]["cost"] if c in rs and rs[c]["success"] else 0 for c in cases]
        axes[0].bar(xs, t, width=0.27, label=LABEL[s])
        axes[1].bar(xs, c_, width=0.27, label=LABEL[s])
    for ax, yl in zip(axes, ["time to first feasible plan [s]", "cost (10 * sum m)"], strict=True):
        ax.set_xticks(range(len(cases)), cases, rotation=60, fontsize=7)
        ax.set_ylabel(yl)
    axes[0].set_yscale("log")
    axes[1].legend(fontsize=7)
    fig.suptitle(title + " (0 / missing bar = no checked plan)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=None, help="model folder (default: models/default/)")
    ap.add_argument("--out", default="experiments/results/2026-12-15/table2")
    ap.add_argument("--problems-dir", default=None, help="problem files to run instead")
    ap.add_argument("--n", type=int, default=10, help="cases (held-out objects)")
    ap.add_argument("--seed", type=int, default=12)
    ap.add_argument("--clutter", type=int, default=5)
    ap.add_argument("--screen-tries", type=int, default=3)
    ap.add_argument("--screen-budget", type=float, default=8.0)
    ap.add_argument("--budget", type=float, default=10.0, help="ESCE / anytime budget [s]")
    ap.add_argument("--budget-es", type=float, default=40.0, help="ES budget [s]")
    ap.add_argument("--solvers", nargs="+", default=list(SOLVERS), choices=SOLVERS)
    ap.add_argument("--section", default="table2")
    ap.add_argument("--title", default="Table II: single-time planning, held-out library objects")
    ap.add_argument("--results-md", default=str(ROOT / "RESULTS.md"))
    ap.add_argument("--report-only", action="store_true", help="only tabulate cached results")
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    model = model_dir(args.model)
    if args.problems_dir or args.report_only:
        cases = folder_cases(Path(args.problems_dir) if args.problems_dir else out / "problems")
    else:
        cases = library_cases(
            out, args.n, args.seed, args.clutter, args.screen_tries, args.screen_budget
        )
    rows = []
    for case in cases:
        for s in args.solvers:
            cache = out / "cases" / f"{case[0]}_{s}.json"
            if args.report_only and not cache.exists():
                continue
            b = args.budget_es if s == "es" else args.budget
            r = run_case(case, s, b, model, out)
            if "setup_s" not in r:  # rows cached before the field existed: from the plan
                pp = out / "plans" / f"{case[0]}_{s}.plan.json"
                st = json.loads(pp.read_text()).get("stats", {}) if pp.exists() else {}
                r["setup_s"], r["depth"] = st.get("setup_s"), st.get("depth")
            rows.append(r)
            print(
                f"{case[0]:>14} {s:>8}: {r['status']} check={r['check_ok']} cost={r['cost']} "
                f"first={r['first_solution_s']} total={r['solver_time_s']}",
                flush=True,
            )
    if not rows:
        print("no results yet")
        return 0
    keys = list(dict.fromkeys(k for r in rows for k in r if k != "anytime")) + ["anytime"]
    with (out / "table2.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({**r, "anytime": json.dumps(r["anytime"])})
    summary = summarize(rows)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    plot(rows, out / "table2.png", args.title)
    shown = [a for a in (argv or sys.argv[1:]) if a != "--report-only"]
    cmd = shlex.join(["python", "experiments/" + Path(__file__).name, *shown])
    png = out / "table2.png"
    png_rel = str(png.relative_to(ROOT)) if png.is_relative_to(ROOT) else str(png)
    md = markdown(summary, rows, args.title, cmd, model, args.problems_dir is None, png_rel)
    write_section(args.section, md, Path(args.results_md))
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
