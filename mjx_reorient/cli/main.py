"""The ``mjx-reorient`` command line.

Every :class:`~mjx_reorient.errors.ReorientError` becomes one line on stderr and a non-zero exit
(2 for bad input, 1 for a failed plan or check); a traceback means a bug.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from mjx_reorient.errors import ReorientError

__all__ = ["main"]


def _fmt_pose(p) -> str:
    return "[" + ", ".join(f"{v:+.4f}" for v in p) + "]"


def print_notes(args, problem) -> None:
    """Print the corrections loading made (``Problem.notes``: snapped poses) as warnings, one line
    each on stderr; every command that loads a problem file calls this."""
    for note in problem.notes:
        print(f"mjx-reorient {args.command}: warning: {note}", file=sys.stderr)


def cmd_scene(args) -> int:
    from mjx_reorient.world.problem import load_problem
    from mjx_reorient.world.scene import write_scene_xml

    problem = load_problem(args.problem)
    print_notes(args, problem)
    out = write_scene_xml(problem, args.out)
    print(f"wrote {out}")
    return 0


def cmd_sample_problem(args) -> int:
    from mjx_reorient.motion.problems import GraspableConfig, sample_graspable_problem
    from mjx_reorient.world.problem import SampleConfig, save_problem

    cfg = GraspableConfig(
        sample=SampleConfig(n_clutter=args.clutter), restricted=not args.unrestricted
    )
    problem = sample_graspable_problem(args.seed, cfg, object_name=args.object)
    out = Path(args.out)
    path = save_problem(problem, out / "problem.json" if out.suffix != ".json" else out)
    print(
        f"wrote {path} (object {problem.object_source.get('library')}, {len(problem.clutter)} clutter)"
    )
    return 0


def cmd_candidates(args) -> int:
    from mjx_reorient.world.problem import load_problem

    if args.m < 1 or args.n < 1:
        from mjx_reorient.errors import InvalidConfig

        raise InvalidConfig(f"--m and --n must be >= 1, got m={args.m}, n={args.n}")
    problem = load_problem(args.problem)
    print_notes(args, problem)
    poses = problem.candidate_poses(m=args.m, n=args.n)
    if args.json:
        print(json.dumps([[float(v) for v in p] for p in poses]))
    else:
        _print_candidates(poses)
    return 0


def _print_candidates(poses) -> None:
    print(f"{len(poses)} candidate poses ([x, y, z, qw, qx, qy, qz]; last = goal):")
    for i, p in enumerate(poses):
        tag = "goal" if i == len(poses) - 1 else f"{i:4d}"
        print(f"  {tag:>4}  {_fmt_pose(p)}")


def cmd_demo(args) -> int:
    from mjx_reorient.cli.view import cmd_demo as demo  # sample, solve, execute, film

    return demo(args)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The CLI's parser; with ``command`` only what that subcommand needs is imported (``""``:
    the overview, every subcommand as a one-line placeholder; None: everything)."""
    parser = argparse.ArgumentParser(
        prog="mjx-reorient",
        description="Plan how a Franka Panda moves an object to a 6-DoF goal pose on a table (MuJoCo/MJX).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "demo",
        help="sample a problem that needs reorientation, solve it, execute it in physics, film it",
    )
    p.add_argument("--seed", type=int, default=0, help="first seed tried")
    p.add_argument("--clutter", type=int, default=5, help="number of clutter objects")
    p.add_argument("--out", default="out/demo", help="output directory")
    from mjx_reorient.cli.view import add_demo_arguments

    add_demo_arguments(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("scene", help="write the complete MJCF of a problem (meshes beside it)")
    p.add_argument("problem", help="problem JSON (format mjx_reorient.problem/1)")
    p.add_argument("--out", required=True, help="output .xml path")
    p.set_defaults(func=cmd_scene)

    p = sub.add_parser(
        "sample-problem", help="write a random valid problem from the object library"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output directory (or .json path)")
    p.add_argument("--clutter", type=int, default=5, help="number of clutter objects")
    p.add_argument("--object", default=None, help="library object name (default: random)")
    p.add_argument(
        "--unrestricted",
        action="store_true",
        help="keep problems without a usable grasp at the start or the goal (default: "
        "resample until both have one)",
    )
    p.set_defaults(func=cmd_sample_problem)

    p = sub.add_parser("candidates", help="print the reorientation pose candidates of a problem")
    p.add_argument("problem")
    p.add_argument("--m", type=int, default=5, help="number of stable normals")
    p.add_argument("--n", type=int, default=6, help="rotations about each normal")
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.set_defaults(func=cmd_candidates)

    builtin = set(sub.choices)
    if command == "":  # the overview (`mjx-reorient --help`): one line per command, no imports
        for _, commands in _EXTENSION_MODULES:
            for name, summary in commands.items():
                sub.add_parser(name, help=summary)
        return parser
    if command in builtin:
        return parser
    for register in _extensions(command):
        register(sub)
    return parser


_EXTENSION_MODULES = (
    (
        "mjx_reorient.cli.plan",
        {
            "solve": "plan a problem and write PLAN.json (+ scene and problem beside it)",
            "check": "kinematic validation of a plan against its scene",
            "execute": "run a plan in MuJoCo physics; non-zero exit on failure",
        },
    ),
    (
        "mjx_reorient.cli.labels",
        {"labels": "generate the PCE dataset: random tcp start/goal poses labelled with plans"},
    ),
    (
        "mjx_reorient.cli.train",
        {
            "train": "train stages I-III (PCE, DQN, refinement) and export the model",
            "eval-pce": "the paper's Table I of a model's PCE",
            "export": "export a run's networks to a model folder the solver loads without JAX",
            "sweep": "PCE hyperparameter sweep",
        },
    ),
    ("mjx_reorient.cli.solve_batch", {"solve-batch": "solve every problem file of a folder"}),
    (
        "mjx_reorient.cli.eval_rpp",
        {"eval-rpp": "the RPP's candidate order vs goal-first, placement, random and ES's oracle"},
    ),
    (
        "mjx_reorient.cli.trajectory",
        {"trajectory": "time a plan within the Panda's joint limits; write TRAJ.npz and TRAJ.csv"},
    ),
    (
        "mjx_reorient.cli.view",
        {
            "render": "film a plan: an MP4 and a PNG strip of key frames (--physics: its execution)",
            "plot": "plot a plan's anytime curve (cost over planning time) as a PNG",
            "view": "interactive 3D page of a plan in the browser, with a timeline scrubber",
        },
    ),
)
"""Modules of later pipeline stages with the commands each registers and a one-line summary of
each (shown by ``mjx-reorient --help`` without importing them). Only the module of the command
being run is imported, since some of them import JAX; a command missing here loads them all."""


def _extensions(command: str | None = None):
    """``register`` functions of the extension modules: those of ``command``, or all of them
    when it is None or not listed in :data:`_EXTENSION_MODULES`."""
    import importlib

    names = [m for m, cmds in _EXTENSION_MODULES if command is None or command in cmds]
    regs = []
    for name in names or [m for m, _ in _EXTENSION_MODULES]:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name != name:
                raise
            continue
        regs.append(mod.register)
    return regs


def _command(argv: list[str]) -> str | None:
    """The subcommand named in ``argv`` ("" when there is none, e.g. ``--help``)."""
    for a in argv:
        if not a.startswith("-"):
            return a
    return ""


_NO_RENDERING = frozenset(
    ("solve", "solve-batch", "check", "scene", "sample-problem", "candidates", "labels")
    + ("trajectory",)
    + ("train", "eval-pce", "export", "sweep", "eval-rpp")
)
"""Commands that never render: they skip the OpenGL set-up, which makes ``import mujoco`` load
PyOpenGL (about 0.2-0.5 s of start-up)."""


_NO_JAX = frozenset(
    ("solve", "solve-batch", "check", "scene", "sample-problem", "candidates", "trajectory")
)
"""Commands that never import JAX: they skip the XLA flag set-up (its version lookup costs
about 0.05-0.1 s)."""


def _setup_rendering() -> None:
    """Offscreen rendering (the demo's PNG, videos) through OSMesa where it is installed. Where it
    is not (a GPU machine), MUJOCO_GL=osmesa would make `import mujoco` itself fail, so leave it
    unset there. Must run before mujoco is imported."""
    import ctypes.util

    if "MUJOCO_GL" not in os.environ and ctypes.util.find_library("OSMesa"):
        os.environ["MUJOCO_GL"] = "osmesa"
    if "MUJOCO_GL" in os.environ:
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command(argv)
    if command not in _NO_RENDERING:
        _setup_rendering()
    if command not in _NO_JAX:
        import mjx_reorient.xla_flags  # noqa: F401  (before anything imports jax)
    parser = build_parser(command)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ReorientError as e:
        print(f"mjx-reorient {args.command}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print(f"mjx-reorient {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
