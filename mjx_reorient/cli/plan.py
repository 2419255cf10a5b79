"""``mjx-reorient solve | check | execute``: plan a problem, validate a plan, run it in physics.

Exit codes: ``solve`` 0 solved, 3 no solution (the plan file is still written, with its reason),
2 bad input; ``check`` 0 a valid solution, 1 a plan with errors or without a solution, 2 bad
input; ``execute`` 0 success in physics, 1 failure or no solution, 2 bad input. A plan file is
read with the problem and the scene MJCF it names (:func:`~mjx_reorient.motion.plan.load_plan_scene`).
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["register", "EXIT_NO_SOLUTION"]

EXIT_NO_SOLUTION = 3
"""Exit code of ``solve`` when the solver found no solution."""


def cmd_solve(args) -> int:
    from mjx_reorient.search.dispatch import SOLVERS, solve
    from mjx_reorient.search.solvers import SolverConfig
    from mjx_reorient.world.problem import load_problem

    problem = load_problem(args.problem)
    if args.solver not in SOLVERS:
        from mjx_reorient.errors import InvalidConfig

        raise InvalidConfig(
            f"--solver {args.solver!r} is unknown; valid solvers: {sorted(SOLVERS)}"
        )
    cfg = SolverConfig(budget=args.budget, max_grasps=args.max_grasps, seed=args.seed)
    if args.candidates != "grasp":
        from dataclasses import replace as _replace

        cfg = _replace(cfg, priority=_replace(cfg.priority, candidates=args.candidates))
    if args.objective != "path_length":
        from dataclasses import replace

        if args.solver != "anytime":
            from mjx_reorient.errors import InvalidConfig

            raise InvalidConfig(f"--objective {args.objective} needs --solver anytime")
        cfg = replace(cfg, priority=replace(cfg.priority, objective=args.objective))
    from mjx_reorient.search.batch import PlanWriter
    from mjx_reorient.search.model import solver_model

    model = solver_model(args.solver, args.model)
    writer = PlanWriter(args.out, problem)  # the first plan on disk at once, then replaced
    plan = solve(problem, args.solver, cfg, model=model, on_improvement=writer)
    out = writer(plan)
    s = plan.stats
    if plan.status == "solved":
        print(
            f"solved: cost {plan.cost:.1f}{_duration_note(plan, problem)}, "
            f"{len(plan.reorientation_poses)} reorientation pose(s), "
            f"first solution {plan.first_solution_s:.2f} s, total {plan.time_s:.2f} s, "
            f"{s.get('n_sequences', 0)} sequences / {s.get('n_segments', 0)} segments planned"
        )
    else:
        print(f"no_solution: {plan.reason} ({plan.time_s:.2f} s)")
        kinds = s.get("failures_by_kind")
        if isinstance(kinds, dict) and kinds:
            print("failures by kind: " + ", ".join(f"{k} {v}" for k, v in kinds.items()))
    for w in s.get("warnings", []) if isinstance(s, dict) else ():
        print(f"warning: {w}")  # e.g. an end the object alone does not stay at in MuJoCo
    print(f"wrote {out}")
    if args.plot and len(plan.anytime):
        from mjx_reorient.viz.plot import plot_anytime

        print(f"wrote {plot_anytime(plan, args.plot)}")
    elif args.plot:
        print(f"no anytime curve to plot (status {plan.status}); {args.plot} not written")
    return 0 if plan.status == "solved" else EXIT_NO_SOLUTION


def _duration_note(plan, problem) -> str:
    """``", duration 9.81 s"``: the length of the plan's timed trajectory at the Panda's limits
    (``mjx-reorient trajectory``), or why it has none."""
    from mjx_reorient.errors import InvalidPlan
    from mjx_reorient.motion.trajectory import plan_duration
    from mjx_reorient.world import robot

    q0 = problem.robot_q if problem.robot_q is not None else robot.HOME_Q
    try:
        return f", duration {plan_duration(plan.steps, q0):.2f} s"
    except InvalidPlan as e:
        return f", no timed trajectory ({e})"


def cmd_check(args) -> int:
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.motion.plan import load_plan_scene

    plan, problem, scene = load_plan_scene(args.plan)
    report = check_plan(plan, problem, scene=scene)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    elif report.ok and plan.status != "solved":
        print(f"no solution to check: the plan has status {plan.status} ({plan.reason})")
    elif report.ok:
        st = report.stats
        print(
            f"ok: {st.get('n_steps')} steps, {st.get('n_waypoints')} waypoints, "
            f"{st.get('n_configs_checked')} configurations checked, final error "
            f"{1000 * st.get('final_pos_err', float('nan')):.1f} mm / "
            f"{st.get('final_rot_err', float('nan')) * 57.29578:.1f} deg"
        )
    else:
        for e in report.errors:
            print(f"error: {e}")
    return 0 if report.ok and plan.status == "solved" else 1


def cmd_execute(args) -> int:
    from mjx_reorient.motion.execution import ExecConfig, execute_plan
    from mjx_reorient.motion.plan import load_plan_scene

    plan, problem, scene = load_plan_scene(args.plan)
    if plan.status != "solved":
        print(f"nothing to execute: the plan has status {plan.status} ({plan.reason})")
        return 1
    video = args.video
    if video is not None and Path(video).suffix.lower() == ".mp4":  # ghost goal, hand camera
        from mjx_reorient.viz.render import PlanRecorder

        video = PlanRecorder(scene, problem.goal_pose, video=video)
    traj = None
    if args.trajectory is not None:
        from mjx_reorient.motion.trajectory import load_trajectory

        traj = load_trajectory(args.trajectory)
    elif args.timed:
        from mjx_reorient.cli.trajectory import timing_config
        from mjx_reorient.motion.trajectory import time_plan
        from mjx_reorient.world import robot

        q0 = problem.robot_q if problem.robot_q is not None else robot.HOME_Q
        traj = time_plan(plan.steps, q0, timing_config(args))
    cfg = ExecConfig(follow_control=args.follow_control)
    res = execute_plan(plan, problem, cfg, video=video, scene=scene, trajectory=traj)
    if plan.cost is not None:
        timing = (
            f"trajectory of {traj.duration:.2f} s at {traj.rate:g} Hz ({args.follow_control})"
            if traj is not None
            else "waypoints at 1 rad/s"
        )
        print(f"plan: cost {plan.cost:.1f}{_duration_note(plan, problem)}; followed: {timing}")
    print(
        f"{'success' if res.success else 'FAILED'}: final pose error {1000 * res.pos_err:.1f} mm, "
        f"{res.rot_err * 57.29578:.1f} deg; arm hit obstacle: {res.arm_hit_obstacle}; "
        f"object dropped: {res.object_dropped}; {res.sim_time:.1f} s simulated in {res.wall_time:.1f} s"
        + ("" if res.success else f"; failed: {', '.join(res.failed_rules)}; {res.reason}")
    )
    if args.json:
        Path(args.json).write_text(json.dumps(res.to_dict(), indent=2))
    return 0 if res.success else 1


def register(sub) -> None:
    """Add the subcommands to the main parser's subparsers."""
    from mjx_reorient.search.model import default_solver

    p = sub.add_parser(
        "solve",
        help="plan a problem and write PLAN.json (+ scene and problem beside it); exit 3 on no solution",
    )
    p.add_argument("problem", help="problem JSON (format mjx_reorient.problem/1)")
    p.add_argument(
        "--solver",
        default=default_solver(),
        help="anytime (learned prioritized; the default once models/default/ holds a model), "
        "esce (PCE-priced), es (exhaustive, real planning; the default without a model)",
    )
    p.add_argument(
        "--model",
        default=None,
        help="model folder (anytime/esce; default models/default/); 'none': a constant PCE and no "
        "RPP (the ablation)",
    )
    p.add_argument("--budget", type=float, default=60.0, help="time budget in seconds")
    p.add_argument("--max-grasps", type=int, default=6, help="grasps tried per object pose")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output plan path (.json)")
    p.add_argument("--plot", default=None, help="also plot the anytime curve to this .png")
    p.add_argument(
        "--candidates",
        choices=("grasp", "paper"),
        default="grasp",
        help="reorientation candidates of anytime/esce: grasp-aware (any resting face, yaw and "
        "free spot, chains when no single pose bridges) or the paper's m x n set at the start",
    )
    p.add_argument(
        "--objective",
        choices=("path_length", "duration"),
        default="path_length",
        help="what the anytime solver keeps the best plan by: the paper's path cost, or the "
        "duration of its timed trajectory (`mjx-reorient trajectory`)",
    )
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser(
        "check",
        help="kinematic validation of a plan against its scene; exit 1 on errors or no solution",
    )
    p.add_argument("plan")
    p.add_argument("--json", action="store_true", help="print the full report as JSON")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("execute", help="run a plan in MuJoCo physics; non-zero exit on failure")
    p.add_argument("plan")
    p.add_argument("--video", default=None, help="write a video (MP4) or keyframes of the run here")
    p.add_argument("--json", default=None, help="write the execution result as JSON here")
    p.add_argument(
        "--timed",
        action="store_true",
        help="follow the plan's timed trajectory (as `mjx-reorient trajectory` makes it) at its "
        "rate instead of the waypoints at 1 rad/s",
    )
    p.add_argument(
        "--trajectory", default=None, help="follow this trajectory file (TRAJ.npz) instead"
    )
    p.add_argument(
        "--follow-control",
        choices=("pd", "position"),
        default="pd",
        help="with --timed / --trajectory: PD tracking of q and qd (default) or position targets",
    )
    from mjx_reorient.cli.trajectory import add_timing_arguments

    add_timing_arguments(p)
    p.set_defaults(func=cmd_execute)
