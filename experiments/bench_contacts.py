"""Issue 9's contact policy: checker speed and verdicts before/after, scene builds, physics criterion.

    python experiments/bench_contacts.py --part checker --out out/bench_contacts_checker.json
    python experiments/bench_contacts.py --part scenes --seeds 0 1 2 3 4 --budget 5
    python experiments/bench_contacts.py --part physics --seeds 0 1 2 3 4 5 6 7 8 9 --budget 20

* ``checker``: :class:`CollisionChecker` of this tree against the one of ``--baseline`` (a git
  commit before the policy, loaded from ``git show``), on the same random configurations of
  ``sample_problem(3)``: checks/s (median of ``--repeats``) free and holding, and how many
  verdicts differ (exact, i.e. real penetration only). Repeats are interleaved.
* ``scenes``: ``solve`` (ES, tiny budget: its start-up; then with ``--budget``) and, for solved
  plans, ``load_plan`` + ``check_plan`` + ``execute_plan`` in one process, counting ``Scene``
  constructions and ``MjSpec.compile`` calls and their time, once with every stage building its own scene (before) and once passing the loaded scene on.
* ``physics``: ES plans of ``sample_problem(seed)``, each checked and executed; success under the
  criterion before the policy (object at the goal, no robot-table/clutter contact) and under
  today's (no counted contact of any rule, no drop), with the failed rules.
"""

from __future__ import annotations

import argparse
import collections
import importlib.util
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from mjx_reorient.motion.check import check_plan
from mjx_reorient.motion.collision import CollisionChecker
from mjx_reorient.motion.execution import execute_plan
from mjx_reorient.world import robot
from mjx_reorient.world import scene as scenelib
from mjx_reorient.world.problem import sample_problem

ROOT = Path(__file__).resolve().parents[1]


def _old_checker_class(commit: str):
    src = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{commit}:mjx_reorient/motion/collision.py"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = Path("/tmp") / f"collision_{commit[:8]}.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location(f"collision_{commit[:8]}", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod.CollisionChecker


def _configs(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.JOINT_LOWER, robot.JOINT_UPPER, size=(n, 7))
    near = robot.HOME_Q + rng.normal(0.0, 0.5, size=(n, 7))
    q[: n // 2] = np.clip(near[: n // 2], robot.JOINT_LOWER, robot.JOINT_UPPER)
    return q


def part_checker(args) -> dict:
    scene = scenelib.Scene(sample_problem(3))
    qs = _configs(args.n, 0)
    t_tcp_obj = np.eye(4)  # the object between the pads, moved out until 1 cm clear of the palm
    probe = CollisionChecker(scene)
    while True:
        probe.set_attached(t_tcp_obj, finger_opening=0.02)
        if probe.attach_distance > 0.01:
            break
        t_tcp_obj[2, 3] += 0.005
    t_palm = np.eye(4)
    t_palm[2, 3] = -0.04  # the object pushed 4 cm into the palm
    checkers = {
        "before": _old_checker_class(args.baseline)(scene),
        "after": CollisionChecker(scene),
    }
    out = {name: {} for name in checkers}
    for state, attach in (("free", None), ("holding", t_tcp_obj), ("palm", t_palm)):
        times = {name: [] for name in checkers}
        for ck in checkers.values():
            if attach is None:
                ck.release()
            else:
                ck.set_attached(attach, finger_opening=0.02)
        for _ in range(args.repeats):  # interleaved, so both see the same machine load
            for name, ck in checkers.items():
                t0 = time.perf_counter()
                ck.is_valid_batch(qs)
                times[name].append(time.perf_counter() - t0)
        for name, ck in checkers.items():
            out[name][state] = {
                "checks_per_s": len(qs) / statistics.median(times[name]),
                "valid_exact": ck.is_valid_batch(qs, exact=True),
            }
    summary = {"n_configs": len(qs), "baseline": args.baseline, "held_offset_m": t_tcp_obj[2, 3]}
    for state in ("free", "holding", "palm"):
        b, a = out["before"][state], out["after"][state]
        summary[state] = {
            "checks_per_s_before": round(b["checks_per_s"]),
            "checks_per_s_after": round(a["checks_per_s"]),
            "valid_exact_before": float(b["valid_exact"].mean()),
            "valid_exact_after": float(a["valid_exact"].mean()),
            "verdicts_differ": int((b["valid_exact"] != a["valid_exact"]).sum()),
        }
    return summary


class _Counter:
    """Counts and times ``Scene.__init__`` and ``MjSpec.compile`` while active."""

    def __init__(self):
        self.n = collections.Counter()
        self.t = collections.Counter()

    def __enter__(self):
        self._compile, self._init = mujoco.MjSpec.compile, scenelib.Scene.__init__
        counter, compile_, init = self, self._compile, self._init

        def compile_wrapped(spec, *a, **k):
            t0 = time.perf_counter()
            try:
                return compile_(spec, *a, **k)
            finally:
                counter.n["compile"] += 1
                counter.t["compile"] += time.perf_counter() - t0

        def init_wrapped(obj, *a, **k):
            t0 = time.perf_counter()
            try:
                return init(obj, *a, **k)
            finally:
                counter.n["scene"] += 1
                counter.t["scene"] += time.perf_counter() - t0

        mujoco.MjSpec.compile = compile_wrapped
        scenelib.Scene.__init__ = init_wrapped
        return self

    def __exit__(self, *exc):
        mujoco.MjSpec.compile, scenelib.Scene.__init__ = self._compile, self._init


def part_scenes(args) -> dict:
    from mjx_reorient.motion.plan import load_plan_scene, save_plan
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig

    rows = []
    solve(sample_problem(0), "es", SolverConfig(budget=1e-4))  # imports (mink) out of the timing
    for seed in args.seeds:
        problem = sample_problem(seed)
        row = {"seed": seed}
        with _Counter() as c:
            t0 = time.perf_counter()
            plan = solve(problem, "es", SolverConfig(budget=1e-4))
            row["solve_startup_s"] = time.perf_counter() - t0
        row["solve_scenes"], row["solve_compiles"] = c.n["scene"], c.n["compile"]
        row["solve_scene_s"], row["solve_compile_s"] = c.t["scene"], c.t["compile"]
        plan = solve(problem, "es", SolverConfig(budget=args.budget, seed=seed))
        row["status"] = plan.status
        rows.append(row)
        if plan.status != "solved":
            continue  # check and execute of a plan without steps build nothing
        path = save_plan(plan, Path(args.tmp) / f"p{seed}.json", problem)
        for mode in ("separate", "shared"):
            with _Counter() as c:
                t0 = time.perf_counter()
                if mode == "separate":
                    from mjx_reorient.motion.plan import load_plan

                    plan, problem = load_plan(path)
                    check_plan(plan, problem)
                    execute_plan(plan, problem)
                else:
                    plan, problem, scene = load_plan_scene(path)
                    check_plan(plan, problem, scene=scene)
                    execute_plan(plan, problem, scene=scene)
                row[f"{mode}_s"] = time.perf_counter() - t0
            row[f"{mode}_scenes"], row[f"{mode}_compiles"] = c.n["scene"], c.n["compile"]
            row[f"{mode}_scene_s"] = c.t["scene"]
    keys = list(dict.fromkeys(k for r in rows for k in r if k not in ("seed", "status")))
    med = {
        k: statistics.median(r[k] for r in rows if k in r)
        for k in keys
        if any(k in r for r in rows)
    }
    return {"rows": rows, "median": med}


def part_physics(args) -> dict:
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig

    rows = []
    for seed in args.seeds:
        problem = sample_problem(seed)
        plan = solve(problem, "es", SolverConfig(budget=args.budget, seed=seed))
        row = {"seed": seed, "status": plan.status, "time_s": plan.time_s}
        if plan.status == "solved":
            rep = check_plan(plan, problem)
            res = execute_plan(plan, problem)
            old_fail = {"not-at-goal", "robot-table", "robot-clutter"}
            row.update(
                check_ok=rep.ok,
                success_new=res.success,
                success_old=not (old_fail & set(res.failed_rules)),
                failed_rules=res.failed_rules,
                reason=res.reason,
            )
        rows.append(row)
        print(json.dumps(row), flush=True)
    solved = [r for r in rows if r["status"] == "solved"]
    rules = collections.Counter(x for r in solved for x in r["failed_rules"])
    return {
        "rows": rows,
        "n": len(rows),
        "n_solved": len(solved),
        "n_check_ok": sum(r["check_ok"] for r in solved),
        "physics_success_old": sum(r["success_old"] for r in solved),
        "physics_success_new": sum(r["success_new"] for r in solved),
        "failed_rules": dict(rules),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("checker", "scenes", "physics"), required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--budget", type=float, default=20.0)
    ap.add_argument("--n", type=int, default=20000, help="configurations (checker part)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--baseline", default="9c90542", help="commit before the contact policy")
    ap.add_argument("--tmp", default="/tmp/bench_contacts")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    fn = {"checker": part_checker, "scenes": part_scenes, "physics": part_physics}[args.part]
    res = {"part": args.part, "argv": sys.argv[1:], "result": fn(args)}
    text = json.dumps(res, indent=1, default=float)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
