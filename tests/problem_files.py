"""Problem files of the tests: a box-shaped user mesh (an STL written beside the JSON), its start
and goal poses and box clutter, the way a user writes one (``mjx_reorient.problem/1``)."""

from __future__ import annotations

import json
from pathlib import Path

FORMAT = "mjx_reorient.problem/1"

FLAT = (1.0, 0.0, 0.0, 0.0)
"""The identity quaternion (w first): a box lying as it was exported."""


BOX = (0.08, 0.04, 0.03)
"""Extents [m] of the solver tests' box: graspable across y from above."""


def yaw_quat(a: float) -> list[float]:
    """The quaternion (w first) of a rotation by ``a`` [rad] about the world z axis."""
    import math

    return [math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)]


def box_clutter(half, pose) -> dict:
    """A clutter box of half sizes ``half`` [m] at ``pose`` (7,), as the problem file holds it."""
    return {"box": [float(h) for h in half], "pose": [float(v) for v in pose]}


def box_problem_file(
    folder: Path,
    extents,
    start,
    goal,
    clutter=(),
    name: str = "p",
    mesh: str = "box",
    scale: float | None = None,
) -> Path:
    """Write ``folder/<mesh>.stl`` (a box of ``extents`` [m], centred on its frame) unless it is
    there, and ``folder/<name>.json``: the mesh, ``start`` and ``goal`` poses (7,) and ``clutter``
    (dicts of :func:`box_clutter`; the key is left out when there is none). ``scale`` is written
    when given. Returns the JSON file's path."""
    import trimesh

    folder = Path(folder)
    stl = folder / f"{mesh}.stl"
    if not stl.exists():
        trimesh.creation.box(extents=tuple(extents)).export(stl)
    obj: dict = {"mesh": stl.name}
    if scale is not None:
        obj["scale"] = float(scale)
    data: dict = {
        "format": FORMAT,
        "object": obj,
        "start_pose": [float(v) for v in start],
        "goal_pose": [float(v) for v in goal],
    }
    if clutter:
        data["clutter"] = list(clutter)
    path = folder / f"{name}.json"
    path.write_text(json.dumps(data))
    return path


def tower_clutter() -> dict:
    """The solver tests' 12 cm tower beside the work area, at (0.3, 0.35)."""
    return box_clutter([0.03, 0.03, 0.06], [0.3, 0.35, 0.06, 1, 0, 0, 0])


def solve_anytime(path, budget: float, held_clearance: float | None = None):
    """``(problem, plan)``: the anytime solver without a model on the problem file ``path``,
    with the held object's lift/set-down clearance [m] set when given."""
    from dataclasses import replace

    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig
    from mjx_reorient.world.problem import load_problem

    problem = load_problem(path)
    cfg = SolverConfig(budget=budget)
    if held_clearance is not None:
        cfg = replace(cfg, sequence=replace(cfg.sequence, held_clearance=held_clearance))
    return problem, solve(problem, "anytime", cfg, model="none")
