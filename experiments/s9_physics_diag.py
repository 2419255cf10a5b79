"""Issue 17 item 5, session 9: classify the physics failures of valid plans.

    nice -n 10 .venv/bin/python experiments/s9_physics_diag.py PLANSDIR [--only n003 n017] \\
        [--out diag.jsonl]

For every plan that is solved and passes ``check`` (or only those named), runs
:func:`mjx_reorient.motion.execution.execute_plan` with the default :class:`ExecConfig` and a
recording wrapper around the runner's step (the physics is not changed), and writes one JSON
line per failing plan: the first event (rule, time, geoms, depth), the plan step it happened in
(index, kind, whether holding) and its phase (``grasp`` close, ``lift``, ``carry``,
``set-down``, ``release``, ``retreat``/``approach`` for free moves, ``settle``), the object's
slip in the hand at that moment and its largest slip before it [mm], and the planned clearance
of the held object to the clutter (along the whole held move, along its lift and set-down
parts: the first and last ``lift_height`` of rise above the pick and place heights) and to the
table during the carry part [mm]. Successful plans give one short line each (``--all``).
``--survey``: no physics, the smallest planned clearances over every holding move of each plan;
``--deviation``: how far the simulated tcp runs off its planned path in the holding moves.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

LIFT = 0.08  # SequenceConfig.lift_height


def _planned_objects(plan, problem, scene):
    """Per step: for a holding move, the object's planned world poses (N, 7) along its
    waypoints and the pick / place poses; None for other steps."""
    from mjx_reorient.geometry import invert, matrix_to_pose, pose_to_matrix
    from mjx_reorient.motion.ik import tcp_pose

    rest = np.asarray(problem.start_pose, float)
    places = [*np.asarray(plan.reorientation_poses, float), np.asarray(problem.goal_pose, float)]
    n_rel, q_last, t_rel, out = 0, None, None, []
    for st in plan.steps:
        info = None
        if st.kind == "grasp":
            t_rel = invert(tcp_pose(scene, q_last)) @ pose_to_matrix(rest)
        elif st.kind == "release":
            rest = places[min(n_rel, len(places) - 1)]
            n_rel += 1
        elif st.holding:
            poses = np.array([matrix_to_pose(tcp_pose(scene, q) @ t_rel) for q in st.q])
            info = dict(poses=poses, pick=rest, place=places[min(n_rel, len(places) - 1)])
        if st.kind == "move":
            q_last = st.q[-1]
        out.append(info)
    return out


def _clearances(checker, info, table_z):
    """Planned clutter clearance [m] of the held object: whole move, lift part, set-down part,
    and its lowest point above the table in the carry part (bounding-box free: mesh distance
    to the table box through the checker's model)."""
    from mjx_reorient.motion.rest_contact import clutter_clearance

    poses = info["poses"]
    z0, z1 = float(info["pick"][2]), float(info["place"][2])
    cl = np.array([clutter_clearance(checker, p, 0.05)[0] for p in poses])
    lift = np.array([p[2] - z0 < LIFT - 1e-3 for p in poses])
    down = np.array([p[2] - z1 < LIFT - 1e-3 for p in poses])
    n = len(poses)
    first_up = np.argmax(~lift) if (~lift).any() else n
    last_up = n - np.argmax(~down[::-1]) if (~down).any() else 0
    lift_part = cl[:first_up] if first_up else cl[:1]
    down_part = cl[last_up:] if last_up < n else cl[-1:]
    carry_z = [p[2] - max(z0, z1) for p in poses[first_up:last_up]]
    return dict(
        clutter_mm=round(1000 * float(cl.min()), 2),
        lift_clutter_mm=round(1000 * float(lift_part.min()), 2),
        setdown_clutter_mm=round(1000 * float(down_part.min()), 2),
        carry_min_rise_mm=round(1000 * float(min(carry_z)), 1) if carry_z else None,
    )


def survey(pf: Path) -> dict | None:
    """The planned clearances of every holding move of a valid plan (no physics)."""
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.motion.collision import CollisionChecker
    from mjx_reorient.motion.plan import load_plan
    from mjx_reorient.world.scene import Scene

    plan, problem = load_plan(pf)
    if plan.status != "solved" or not check_plan(plan, problem).ok:
        return None
    scene = Scene(problem)
    checker = CollisionChecker(scene)
    moves = [_clearances(checker, i, 0.0) for i in _planned_objects(plan, problem, scene) if i]
    return {
        "plan": pf.name.split(".")[0],
        "moves": len(moves),
        "lift_clutter_mm": min(m["lift_clutter_mm"] for m in moves),
        "setdown_clutter_mm": min(m["setdown_clutter_mm"] for m in moves),
        "clutter_mm": min(m["clutter_mm"] for m in moves),
        "carry_min_rise_mm": min(
            (m["carry_min_rise_mm"] for m in moves if m["carry_min_rise_mm"] is not None),
            default=None,
        ),
    }


def deviation(pf: Path) -> dict | None:
    """How far the tcp runs off its planned path in physics during the holding moves [mm]:
    the largest distance from the simulated tcp to the planned tcp polyline (joint path
    densified to 2 mrad), in the lift and set-down parts (tcp within 8 cm of rise of the
    move's ends) and in the carry part."""
    from mjx_reorient.motion import execution
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.motion.ik import tcp_pose
    from mjx_reorient.motion.plan import load_plan
    from mjx_reorient.world.scene import Scene

    plan, problem = load_plan(pf)
    if plan.status != "solved" or not check_plan(plan, problem).ok:
        return None
    cur = {"i": -1}
    rec: dict[int, list] = {}
    orig_step, orig_do = execution._Runner.step, execution._do_step

    def step(self):
        orig_step(self)
        if plan.steps[cur["i"]].kind == "move" and plan.steps[cur["i"]].holding:
            rec.setdefault(cur["i"], []).append(self.data.site_xpos[self.tcp].copy())

    def do_step(run, i, *a):
        cur["i"] = i
        return orig_do(run, i, *a)

    execution._Runner.step, execution._do_step = step, do_step
    try:
        res = execution.execute_plan(plan, problem)
    finally:
        execution._Runner.step, execution._do_step = orig_step, orig_do
    scene = Scene(problem)
    ends, carry = 0.0, 0.0
    for i, xs in rec.items():
        q = plan.steps[i].q
        qs = [q[0]]
        for a, b in zip(q[:-1], q[1:], strict=True):
            n = max(1, int(np.ceil(np.abs(b - a).max() / 0.002)))
            qs += [a + (b - a) * (k / n) for k in range(1, n + 1)]
        planned = np.array([tcp_pose(scene, x)[:3, 3] for x in qs])
        z0, z1 = planned[0, 2], planned[-1, 2]
        for x in xs:
            dev = float(np.linalg.norm(planned - x, axis=1).min())
            end = (x[2] - z0 < LIFT - 0.005 and np.linalg.norm(x[:2] - planned[0, :2]) < 0.05) or (
                x[2] - z1 < LIFT - 0.005 and np.linalg.norm(x[:2] - planned[-1, :2]) < 0.05
            )
            if end:
                ends = max(ends, dev)
            else:
                carry = max(carry, dev)
    return {
        "plan": pf.name.split(".")[0],
        "success": res.success,
        "lift_setdown_dev_mm": round(1000 * ends, 2),
        "carry_dev_mm": round(1000 * carry, 2),
    }


def diagnose(pf: Path, keep_success: bool) -> dict | None:
    from mjx_reorient.motion import execution
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.motion.collision import CollisionChecker
    from mjx_reorient.motion.plan import load_plan
    from mjx_reorient.world.scene import Scene

    plan, problem = load_plan(pf)
    if plan.status != "solved" or not check_plan(plan, problem).ok:
        return None
    cur = {"i": -1, "ref": None, "rel": None}
    rec: list[tuple] = []  # (t, step, slip [m], object xyz, turn in the hand [rad])
    orig_step = execution._Runner.step
    orig_do = execution._do_step

    def step(self):
        orig_step(self)
        slip = (
            float(np.linalg.norm(self.object_in_tcp() - self.grasp_rel))
            if self.grasp_rel is not None
            else 0.0
        )
        turn = 0.0
        if self.grasp_rel is not None:
            d = self.data
            r = d.site_xmat[self.tcp].reshape(3, 3).T @ d.xmat[self.obj_body].reshape(3, 3)
            if cur["rel"] is not self.grasp_rel:  # a new grasp: its rotation is the reference
                cur["rel"], cur["ref"] = self.grasp_rel, r
            c = (np.trace(cur["ref"].T @ r) - 1.0) / 2.0
            turn = float(np.arccos(np.clip(c, -1.0, 1.0)))
        rec.append((float(self.data.time), cur["i"], slip, self._object_pos().copy(), turn))

    def do_step(run, i, *a):
        cur["i"] = i
        return orig_do(run, i, *a)

    execution._Runner.step, execution._do_step = step, do_step
    try:
        res = execution.execute_plan(plan, problem)
    finally:
        execution._Runner.step, execution._do_step = orig_step, orig_do
    name = pf.name.split(".")[0]
    if res.success:
        return {"plan": name, "success": True} if keep_success else None
    ev = sorted(res.violations or [], key=lambda v: v["time"])
    first = dict(ev[0]) if ev else {"rule": (res.failed_rules or ["?"])[0], "time": None}
    t_ev = first.get("time")
    if t_ev is None and res.drop_time is not None:
        first, t_ev = {"rule": "dropped", "time": res.drop_time}, res.drop_time
    times = np.array([r[0] for r in rec])
    k = int(np.searchsorted(times, t_ev)) if t_ev is not None else len(rec) - 1
    k = min(k, len(rec) - 1)
    si = rec[k][1]
    scene = Scene(problem)
    infos = _planned_objects(plan, problem, scene)
    out = {
        "plan": name,
        "success": False,
        "failed": res.failed_rules,
        "first": first.get("rule"),
        "t": None if t_ev is None else round(float(t_ev), 3),
        "geoms": [first.get("geom1"), first.get("geom2")],
        "depth_mm": round(1000 * float(first.get("depth", 0.0)), 2),
        "step": si,
        "n_steps": len(plan.steps),
        "pos_err_mm": round(1000 * res.pos_err, 1),
        "rot_err_deg": round(float(np.degrees(res.rot_err)), 1),
    }
    st = plan.steps[si] if 0 <= si < len(plan.steps) else None
    phase = "settle" if st is None else st.kind
    if st is not None and st.kind == "move":
        if st.holding:
            info = infos[si]
            xyz = rec[k][3]
            z0, z1 = float(info["pick"][2]), float(info["place"][2])
            d0 = float(np.linalg.norm(xyz[:2] - info["pick"][:2]))
            d1 = float(np.linalg.norm(xyz[:2] - info["place"][:2]))
            phase = (
                "lift"
                if d0 < 0.02 and xyz[2] - z0 < LIFT
                else "set-down"
                if d1 < 0.02 and xyz[2] - z1 < LIFT
                else "carry"
            )
            out["rise_mm"] = round(1000 * float(xyz[2] - min(z0, z1)), 1)
            checker = CollisionChecker(scene)
            out.update(_clearances(checker, info, 0.0))
        else:
            prev = plan.steps[si - 1].kind if si > 0 else ""
            phase = "retreat/approach" if prev == "release" else "approach"
    elif st is not None and st.kind == "grasp":
        phase = "grasp"
    out["phase"] = phase
    slips = [r[2] for r in rec[: k + 1]]
    out["slip_mm"] = round(1000 * rec[k][2], 2)
    out["max_slip_before_mm"] = round(1000 * max(slips), 2) if slips else 0.0
    out["turn_deg"] = round(float(np.degrees(rec[k][4])), 2)
    out["max_turn_before_deg"] = round(float(np.degrees(max(r[4] for r in rec[: k + 1]))), 2)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("plans", type=Path)
    ap.add_argument("--only", nargs="+")
    ap.add_argument("--all", action="store_true", help="also a line per succeeding plan")
    ap.add_argument("--survey", action="store_true", help="planned clearances only, no physics")
    ap.add_argument("--deviation", action="store_true", help="tcp off its planned path [mm]")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    files = sorted(args.plans.glob("*.plan.json"))
    if args.only:
        files = [f for f in files if f.name.split(".")[0] in args.only]
    if not files:
        print(f"s9_physics_diag: error: no matching *.plan.json in {args.plans}", file=sys.stderr)
        return 2
    rows = []
    for pf in files:
        if args.survey:
            row = survey(pf)
        elif args.deviation:
            row = deviation(pf)
        else:
            row = diagnose(pf, args.all)
        if row is not None:
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.out:
        args.out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
