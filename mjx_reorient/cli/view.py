"""``mjx-reorient render | plot | view``: see a plan as a video and key-frame strip, its anytime
curve as a PNG, or an interactive 3D page in the browser (viser).

Exit codes: 0 written (``view``: served until Ctrl-C or ``--serve-for``); 1 a plan that is invalid,
has no solution or (``plot``) no anytime trace, or a ``--physics`` run that failed (the video is
still written); 2 bad options. ``demo`` (registered by :mod:`mjx_reorient.cli.main`): 0 when its
plan passes the check and the physics run, 1 otherwise.
"""

from __future__ import annotations

import sys

__all__ = ["register"]


def _render_config(args):
    from mjx_reorient.viz.render import RenderConfig

    w, h = args.size
    return RenderConfig(width=w, height=h, fps=args.fps, distance=args.distance)


def cmd_render(args) -> int:
    from mjx_reorient.errors import InvalidConfig
    from mjx_reorient.motion.plan import load_plan_scene
    from mjx_reorient.viz.render import render_plan

    if args.out is None and args.strip is None:
        raise InvalidConfig("render: give --out VIDEO.mp4, --strip STRIP.png or both")
    cfg = _render_config(args)
    plan, problem, scene = load_plan_scene(args.plan)
    res = render_plan(plan, problem, scene, args.out, args.strip, cfg, physics=args.physics)
    what = "physics execution" if args.physics else "kinematic replay"
    print(
        f"rendered the {what}: {res.duration_s:.1f} s of plan, {res.n_frames} frames, "
        f"{res.n_keyframes} key frames in {res.wall_s:.1f} s"
    )
    ok = True
    if res.execution is not None:
        ex = res.execution
        ok = bool(ex["success"])
        print(
            f"{'success' if ok else 'FAILED'}: final pose error {1000 * ex['pos_err']:.1f} mm, "
            f"{ex['rot_err'] * 57.29578:.1f} deg" + ("" if ok else f"; {ex['reason']}")
        )
    for path in (res.video, res.strip):
        if path:
            print(f"wrote {path}")
    return 0 if ok else 1


def cmd_plot(args) -> int:
    from mjx_reorient.motion.plan import load_plan
    from mjx_reorient.viz.plot import plot_anytime

    plan, _ = load_plan(args.plan)
    print(f"wrote {plot_anytime(plan, args.out)}")
    return 0


def cmd_view(args) -> int:
    from mjx_reorient.motion.plan import load_plan_scene
    from mjx_reorient.viz.view import PlanView

    plan, problem, scene = load_plan_scene(args.plan)
    view = PlanView(plan, problem, scene, fps=args.fps)
    server = view.serve(args.host, args.port)
    print(
        f"serving {args.plan} on http://{args.host}:{server.get_port()} "
        f"({len(view.frames.times)} frames, {len(view.candidates)} candidate poses); Ctrl-C stops",
        flush=True,
    )
    try:
        view.wait(args.serve_for)
    finally:
        server.stop()
    return 0


def _direct_fails(problem, budget: float) -> tuple[bool, str]:
    """Whether the direct pick-and-place (no reorientation) fails: ES over the goal alone and one
    candidate (``m = n = 1``), which plans the direct sequence first with every grasp pair."""
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig

    plan = solve(problem, "es", SolverConfig(m=1, n=1, budget=budget))
    s = plan.stats
    costs, done = s.get("candidate_costs") or [None], s.get("candidate_done") or [False]
    if costs[-1] is not None:
        return False, f"the direct sequence works (cost {costs[-1]:.0f})"
    if not done[-1]:
        return False, "the direct sequence was not tried to the end within the budget"
    kinds = s.get("failures_by_kind") or {}
    return True, "the direct sequence fails (" + ", ".join(
        f"{k} {v}" for k, v in kinds.items()
    ) + ")"


def cmd_demo(args) -> int:
    """Sample a problem that needs reorientation, solve it, check it, execute it in physics and
    film that (``plan.mp4``, ``strip.png``), plot its anytime curve (``anytime.png``)."""
    import time
    from pathlib import Path

    from mjx_reorient.errors import InvalidConfig, InvalidProblem, PlanningFailure
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.motion.problems import GraspableConfig, sample_graspable_problem
    from mjx_reorient.search.batch import PlanWriter
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.model import default_solver, solver_model
    from mjx_reorient.search.solvers import SolverConfig
    from mjx_reorient.viz.plot import plot_anytime
    from mjx_reorient.viz.render import render_plan
    from mjx_reorient.world.problem import SampleConfig
    from mjx_reorient.world.scene import Scene

    if args.tries < 1 or args.budget <= 0 or args.screen_budget <= 0:
        raise InvalidConfig("demo: --tries must be >= 1, --budget and --screen-budget > 0")
    out = Path(args.out)
    t0 = time.perf_counter()
    solver = args.solver or default_solver()
    model = solver_model(solver, None)
    cfg = GraspableConfig(sample=SampleConfig(n_clutter=args.clutter))
    for seed in range(args.seed, args.seed + args.tries):
        try:
            problem = sample_graspable_problem(seed, cfg)
        except InvalidProblem as e:
            print(f"seed {seed}: skipped ({e})")
            continue
        name = problem.object_source.get("library")
        needs, why = _direct_fails(problem, args.screen_budget)
        print(f"seed {seed} ({name}): {why}", flush=True)
        if not needs:
            continue
        t1 = time.perf_counter()
        writer = PlanWriter(out / "plan.json", problem)
        plan = solve(problem, solver, SolverConfig(budget=args.budget, seed=seed), model=model,
                     on_improvement=writer)  # fmt: skip
        writer(plan)
        if plan.status != "solved":
            print(f"seed {seed}: {solver} found no plan ({plan.reason}); next seed")
            continue
        print(
            f"solved with {solver} in {plan.time_s:.1f} s (first plan {plan.first_solution_s:.1f} s): "
            f"cost {plan.cost:.0f}, {len(plan.reorientation_poses)} reorientation pose(s)"
        )
        scene = Scene(problem)
        report = check_plan(plan, problem, scene=scene)
        print("kinematic check: " + ("ok" if report.ok else "; ".join(report.errors[:3])))
        t2 = time.perf_counter()
        res = render_plan(plan, problem, scene, out / "plan.mp4", out / "strip.png",
                          _render_config(args), physics=True)  # fmt: skip
        ex = res.execution
        print(
            f"physics: {'success' if ex['success'] else 'FAILED'}, final error "
            f"{1000 * ex['pos_err']:.1f} mm / {ex['rot_err'] * 57.29578:.1f} deg"
            + ("" if ex["success"] else f" ({ex['reason']})")
            + f"; {res.n_frames} frames filmed in {res.wall_s:.1f} s"
        )
        if len(plan.anytime):
            plot_anytime(plan, out / "anytime.png")
        print(
            f"timing: screening {t1 - t0:.1f} s, solve {t2 - t1:.1f} s, check + physics + render "
            f"{time.perf_counter() - t2:.1f} s, total {time.perf_counter() - t0:.1f} s"
        )
        files = ["plan.json", "plan.mp4", "strip.png"] + (
            ["anytime.png"] if len(plan.anytime) else []
        )
        print("wrote " + ", ".join(str(out / f) for f in files))
        return 0 if ex["success"] and report.ok else 1
    raise PlanningFailure(
        f"no problem needing reorientation solved among seeds {args.seed}..{args.seed + args.tries - 1}"
    )


def add_demo_arguments(p) -> None:
    """The ``demo`` command's options (registered by :mod:`mjx_reorient.cli.main`)."""
    p.add_argument("--solver", default=None, help="default: anytime with models/default/, else es")
    p.add_argument("--budget", type=float, default=60.0, help="solver time budget [s]")
    p.add_argument("--screen-budget", type=float, default=20.0,
                   help="time [s] to show that a problem's direct sequence fails")  # fmt: skip
    p.add_argument(
        "--tries", type=int, default=10, help="seeds tried for a problem that needs reorientation"
    )
    p.add_argument("--size", type=_size, default=(640, 480), help="video frame size WIDTHxHEIGHT")
    p.add_argument("--fps", type=float, default=30.0, help="video frames per simulated second")
    p.add_argument("--distance", type=float, default=0.7, help="camera distance from the hand [m]")


def _size(text: str) -> tuple[int, int]:
    import argparse

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT, e.g. 640x480, got {text!r}"
        ) from None
    return w, h


def register(sub) -> None:
    """Add the subcommands to the main parser's subparsers."""
    p = sub.add_parser("render", help="film a plan: an MP4 and a PNG strip of key frames")
    p.add_argument("plan", help="plan JSON (with its problem and scene files beside it)")
    p.add_argument("--out", default=None, help="output video (.mp4)")
    p.add_argument(
        "--strip", default=None, help="output key-frame strip (.png): start, grasps, releases, end"
    )
    p.add_argument(
        "--physics",
        action="store_true",
        help="film the physics execution, not the kinematic replay",
    )
    p.add_argument("--size", type=_size, default=(640, 480), help="frame size WIDTHxHEIGHT (even)")
    p.add_argument("--fps", type=float, default=30.0, help="frames per second of plan time")
    p.add_argument("--distance", type=float, default=0.7, help="camera distance from the hand [m]")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser(
        "plot", help="plot a plan's anytime curve (cost over planning time) as a PNG"
    )
    p.add_argument("plan")
    p.add_argument("--out", required=True, help="output .png")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser(
        "view", help="interactive 3D page of a plan in the browser (viser), with a timeline"
    )
    p.add_argument("plan")
    p.add_argument(
        "--host", default="127.0.0.1", help="address to serve on (default: this machine only)"
    )
    p.add_argument("--port", type=int, default=8080)
    p.add_argument(
        "--fps", type=float, default=10.0, help="timeline frames per second of plan time"
    )
    p.add_argument(
        "--serve-for",
        type=float,
        default=0.0,
        help="stop after this many seconds (0: until Ctrl-C)",
    )
    p.set_defaults(func=cmd_view)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("run through `mjx-reorient`")
