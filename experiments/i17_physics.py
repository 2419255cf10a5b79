"""Issue 17 item 5 (physics that holds): solve a problem set once, keep the plans, then replay
them in MuJoCo physics under different :class:`ExecConfig` settings.

    nice -n 10 .venv/bin/python experiments/i17_physics.py solve \\
        --problems experiments/problems/novel_dev/problems --out out/i17p/plans
    nice -n 10 .venv/bin/python experiments/i17_physics.py exec out/i17p/plans \\
        --set grip_force=70 --out out/i17p/grip70.csv

``exec`` writes one CSV row per solved plan that passes ``check``: physics success, the first
failure event (as issue17_eval.py), the largest slip of the object in the tcp frame while held,
the deepest held object-table contact and the largest table force on the held object [N] (also
during the set-downs alone: the moves that end in a release, and the releases), how many
set-downs the guard stopped, and the physics wall time. ``--set KEY=VALUE`` overrides an
``ExecConfig`` field (numbers, ``none``, ``true`` / ``false``). A broken plan file gives one line.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
import time
from collections import Counter
from dataclasses import fields
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from issue17_eval import _events, _hold_config, _warm_grasps  # noqa: E402

FIELDS = [
    "plan",
    "success",
    "first",
    "events",
    "max_slip_mm",
    "max_table_mm",
    "max_table_N",
    "setdown_N",
    "setdown_mm",
    "set_downs",
    "pos_err_mm",
    "rot_err_deg",
    "wall_s",
    "sim_s",
]


def _value(text: str):
    t = text.strip().lower()
    if t == "none":
        return None
    if t in ("true", "false"):
        return t == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def config_from(sets: list[str]):
    from mjx_reorient.motion.execution import ExecConfig

    names = {f.name for f in fields(ExecConfig)}
    kw = {}
    for s in sets or []:
        k, sep, v = s.partition("=")
        if not sep or k not in names:
            raise SystemExit(
                f"i17_physics: error: --set {s!r}: not KEY=VALUE of an ExecConfig field"
            )
        kw[k] = _value(v)
    return ExecConfig(**kw)


def cmd_solve(args) -> int:
    from mjx_reorient.errors import ReorientError
    from mjx_reorient.motion.plan import save_plan
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig
    from mjx_reorient.world.problem import load_problem

    for pf in sorted(args.problems.glob("*.json")):
        dst = args.out / f"{pf.stem}.plan.json"
        if dst.exists():
            continue
        try:
            problem = load_problem(pf)
        except ReorientError as e:  # e.g. a mesh whose convex decomposition fails: no plan file
            print(
                json.dumps({"problem": pf.stem, "status": "load_error", "why": str(e)}), flush=True
            )
            continue
        cfg = SolverConfig(budget=args.budget)
        if args.set_down_clearance is not None:  # a proposed SequenceConfig field
            from dataclasses import fields, replace

            if "set_down_clearance" not in {f.name for f in fields(cfg.sequence)}:
                raise SystemExit("i17_physics: error: this code has no set_down_clearance")
            seq = replace(cfg.sequence, set_down_clearance=args.set_down_clearance)
            cfg = replace(cfg, sequence=seq)
        if args.hold_weight is not None:  # the grasp hold ranking (GraspConfig.hold_weight)
            from dataclasses import replace

            cfg = replace(cfg, grasps=_hold_config(problem, cfg, args.hold_weight))
        _warm_grasps(problem, cfg)
        t = time.perf_counter()
        plan = solve(problem, args.solver, cfg)
        save_plan(plan, dst, problem)
        print(
            json.dumps(
                {"problem": pf.stem, "status": plan.status, "s": round(time.perf_counter() - t, 2)}
            ),
            flush=True,
        )
    return 0


def _execute(plan, problem, cfg, timed=False):
    """execute_plan, also measuring the largest slip [m] of the held object in the tcp frame,
    the deepest object-table contact [m] and the largest table force [N] on the object while it
    is held, and the largest force and depth during the set-downs (a move that ends in a release,
    from when the object has left the table, and the release) (the step wrapped, not changed)."""
    import mujoco
    import numpy as np

    from mjx_reorient.motion import execution

    seen = {
        "slip": 0.0,
        "table": 0.0,
        "force": 0.0,
        "down": False,
        "air": False,
        "sd_N": 0.0,
        "sd_m": 0.0,
    }
    f6 = np.zeros(6)
    orig = execution._Runner.step

    def step(self):
        orig(self)
        if self.grasp_rel is not None:
            s = float(np.linalg.norm(self.object_in_tcp() - self.grasp_rel))
            seen["slip"] = max(seen["slip"], s)
        if self.state != execution.ContactState.FREE and self.data.ncon:
            c = self.data.contact
            g, dist = c.geom[: self.data.ncon], c.dist[: self.data.ncon]
            tab = self.scene.table_geom
            hit = ((g[:, 0] == tab) & self.is_object[g[:, 1]]) | (
                (g[:, 1] == tab) & self.is_object[g[:, 0]]
            )
            if not hit.any():
                seen["air"] = True  # the object is off the table: a set-down may follow
            else:
                seen["table"] = max(seen["table"], float(-dist[hit].min()))
                f = 0.0
                for i in np.nonzero(hit)[0]:
                    mujoco.mj_contactForce(self.model, self.data, int(i), f6)
                    f += float(f6[0])
                seen["force"] = max(seen["force"], f)
                if seen["down"] and seen["air"]:
                    seen["sd_N"] = max(seen["sd_N"], f)
                    seen["sd_m"] = max(seen["sd_m"], float(-dist[hit].min()))

    def phase(orig_step):
        def wrapped(run, *args):  # (run, [traj,] i, step, unconverged[, down]), any version
            i = next(a for a in args if isinstance(a, int))
            st = plan.steps[i]
            nxt = plan.steps[i + 1].kind if i + 1 < len(plan.steps) else ""
            seen["down"] = st.kind == "release" or (st.kind == "move" and nxt == "release")
            seen["air"] = seen["air"] and st.kind == "release"  # a move starts on the table
            return orig_step(run, *args)

        return wrapped

    steppers = {k: getattr(execution, k) for k in ("_do_step", "_follow_step")}
    execution._Runner.step = step
    for k, f in steppers.items():
        setattr(execution, k, phase(f))
    try:
        traj = None
        if timed:  # the plan's jerk-limited trajectory (mjx-reorient execute --timed)
            from mjx_reorient.motion.trajectory import time_plan
            from mjx_reorient.world import robot

            q0 = problem.robot_q if problem.robot_q is not None else robot.HOME_Q
            traj = time_plan(plan.steps, q0)
        res = execution.execute_plan(plan, problem, cfg, trajectory=traj)
    finally:
        execution._Runner.step = orig
        for k, f in steppers.items():
            setattr(execution, k, f)
    return res, seen["slip"], seen["table"], seen["force"], seen["sd_N"], seen["sd_m"]


def cmd_exec(args) -> int:
    from mjx_reorient.errors import InvalidPlan
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.motion.plan import load_plan

    cfg = config_from(args.set)
    files = sorted(args.plans.glob("*.plan.json"))
    if args.only:
        files = [f for f in files if f.name.split(".")[0] in args.only]
    if not files:
        print(f"i17_physics: error: no *.plan.json in {args.plans}", file=sys.stderr)
        return 2
    rows = []
    for pf in files:
        try:
            plan, problem = load_plan(pf)
        except InvalidPlan as e:
            print(f"i17_physics: {pf.name}: skipped: {e}", file=sys.stderr)
            continue
        if plan.status != "solved" or not check_plan(plan, problem).ok:
            continue
        res, slip, table, force, sd_force, sd_depth = _execute(plan, problem, cfg, args.timed)
        stops = getattr(res, "set_down_stops", None)  # the guarded set-down (session 7 on)
        ev = _events(res)
        row = dict(
            plan=pf.name.split(".")[0],
            success=res.success,
            first=ev[0][1] if ev else "",
            events=" ".join(f"{r}@{t:.2f}" for t, r in ev)[:300],
            max_slip_mm=round(slip * 1000, 2),
            max_table_mm=round(table * 1000, 2),
            max_table_N=round(force, 1),
            setdown_N=round(sd_force, 1),
            setdown_mm=round(sd_depth * 1000, 2),
            set_downs="" if stops is None else f"{len(stops)} stopped",
            pos_err_mm=round(res.pos_err * 1000, 2),
            rot_err_deg=round(float(res.rot_err) * 57.29578, 2),
            wall_s=round(res.wall_time, 2),
            sim_s=round(res.sim_time, 2),
        )
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("w", newline="") as f:
            w = csv.DictWriter(f, FIELDS)
            w.writeheader()
            w.writerows(rows)
    ok = sum(r["success"] for r in rows)
    fails = Counter(r["first"] for r in rows if not r["success"])
    print(
        f"{len(rows)} valid plans, {ok} succeed ({100.0 * ok / max(1, len(rows)):.1f}%); "
        f"first failures {dict(fails)}; physics wall median "
        f"{statistics.median(r['wall_s'] for r in rows):.2f} s, sim median "
        f"{statistics.median(r['sim_s'] for r in rows):.2f} s; settings {args.set or []}"
        + (" timed" if args.timed else "")
    )
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("solve")
    s.add_argument("--problems", type=Path, required=True)
    s.add_argument("--out", type=Path, required=True)
    s.add_argument("--solver", default="anytime")
    s.add_argument("--budget", type=float, default=10.0)
    s.add_argument("--hold-weight", type=float, default=None)
    s.add_argument("--set-down-clearance", type=float, default=None, help="[m]")
    e = sub.add_parser("exec")
    e.add_argument("plans", type=Path)
    e.add_argument("--set", action="append", default=[], help="ExecConfig KEY=VALUE")
    e.add_argument("--only", nargs="+")
    e.add_argument("--timed", action="store_true", help="follow the timed trajectory")
    e.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    return cmd_solve(args) if args.cmd == "solve" else cmd_exec(args)


if __name__ == "__main__":
    sys.exit(main())
