"""Multi-step reorientation: a user mesh whose goal needs more than one intermediate placement.

The object is an octagonal prism (a mesh file written here, loaded through the problem file like
any user mesh) lying on a side facet; the goal is the same prism rolled by ``--roll`` degrees
about its long axis, elsewhere on the table. Each pick-and-place can roll it only as far as the
approach directions allowed at both ends (upper hemisphere) and the arm's reach permit, so a
large roll needs several placements. The script solves the problem with the anytime solver
limited to one intermediate pose (the paper's setting) and then with up to ``--max-depth``,
checks every plan with ``check_plan`` and writes them with a JSON summary.

Example::

    .venv/bin/python experiments/multistep.py --model MODEL_DIR --out out/multistep
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation


def prism_problem(
    out: Path, roll_deg: float, sections: int = 8, x: float = 0.45, dy: float = 0.15
) -> Path:
    """Write ``prism.stl`` and ``problem.json`` into ``out``; returns the problem file."""
    import trimesh

    from mjx_reorient.world import objects as objlib
    from mjx_reorient.world.placements import resting_height
    from mjx_reorient.world.problem import FORMAT, load_problem

    out.mkdir(parents=True, exist_ok=True)
    mesh = trimesh.creation.cylinder(radius=0.03, height=0.12, sections=sections)
    mesh.export(out / "prism.stl")
    obj = objlib.load_mesh_object(out / "prism.stl")
    # Axis along world x, a side facet down: the facet normals of trimesh's polygon sit between
    # its vertices, half a section off the vertex angles.
    half = np.pi / sections
    r0 = Rotation.from_euler("x", -np.pi / 2 + half) * Rotation.from_euler("y", np.pi / 2)
    rolled = Rotation.from_euler("x", np.deg2rad(roll_deg)) * r0

    def pose(rot, x, y):
        m = rot.as_matrix()
        z = resting_height(obj, m, 0.0)
        qx, qy, qz, qw = rot.as_quat()
        return [x, y, float(z), float(qw), float(qx), float(qy), float(qz)]

    data = {
        "format": FORMAT,
        "object": {"mesh": "prism.stl", "scale": 1.0},
        "start_pose": pose(r0, x, -dy),
        "goal_pose": pose(rolled, x, dy),
        "clutter": [],
    }
    path = out / "problem.json"
    path.write_text(json.dumps(data, indent=1))
    load_problem(path)  # validates: both poses rest on the table
    return path


def main(argv=None) -> int:
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.search.batch import PlanWriter
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.model import get_model
    from mjx_reorient.search.solvers import SolverConfig
    from mjx_reorient.world.problem import load_problem

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--out", default="out/multistep")
    ap.add_argument("--roll", type=float, default=180.0, help="roll of the goal in [deg]")
    ap.add_argument("--sections", type=int, default=8)
    ap.add_argument(
        "--x", type=float, default=0.45, help="distance of both poses from the base [m]"
    )
    ap.add_argument("--dy", type=float, default=0.15, help="start at y = -dy, goal at +dy [m]")
    ap.add_argument("--budget", type=float, default=120.0)
    ap.add_argument("--max-depth", type=int, default=2)
    args = ap.parse_args(argv)
    out = Path(args.out)
    pf = prism_problem(out, args.roll, args.sections, args.x, args.dy)
    problem = load_problem(pf)
    model = get_model(args.model)
    base = SolverConfig(budget=args.budget)
    summary = {"problem": str(pf), "roll_deg": args.roll, "runs": []}
    for depth in sorted({1, args.max_depth}):
        cfg = replace(base, priority=replace(base.priority, max_depth=depth))
        plan_file = out / f"plan_depth{depth}.json"
        writer = PlanWriter(plan_file, problem)
        plan = solve(problem, "anytime", cfg, model, on_improvement=writer)
        writer(plan)
        ok = check_plan(plan, problem).ok if plan.status == "solved" else False
        row = {
            "max_depth": depth,
            "status": plan.status,
            "intermediate_poses": len(plan.reorientation_poses),
            "cost": plan.cost,
            "first_solution_s": plan.first_solution_s,
            "time_s": plan.time_s,
            "budget_exhausted": plan.stats.get("budget_exhausted"),
            "n_chains": plan.stats.get("n_chains"),
            "n_sequences": plan.stats.get("n_sequences"),
            "check_plan_ok": ok,
            "reason": plan.reason,
            "plan": str(plan_file),
        }
        summary["runs"].append(row)
        print(json.dumps(row))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"wrote {out / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
