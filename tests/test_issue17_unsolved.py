"""Issue 17, the problems left unsolved: a goal closer to clutter than the planning padding is
planned (real planning, checked), and the verdicts of the impossible ones say why."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from problem_files import FLAT, box_clutter, box_problem_file

from mjx_reorient.search.chain_proof import fewest_poses
from mjx_reorient.search.verdicts import no_plan_verdict

EXT = (0.10, 0.05, 0.022)  # the slab [m]


def _slab_near_box(folder: Path, gap: float) -> Path:
    """A slab moved 0.3 m across the table (no reorientation) to a goal ``gap`` [m] from a
    box's face (the box stands beside the goal's +x end)."""
    goal = [0.50, 0.15, EXT[2] / 2]
    half = [0.03, 0.04, 0.035]
    box_x = goal[0] + EXT[0] / 2 + gap + half[0]
    start = [0.50, -0.15, EXT[2] / 2, *FLAT]
    box = box_clutter(half, [box_x, goal[1], half[2], *FLAT])
    return box_problem_file(folder, EXT, start, [*goal, *FLAT], [box], "slab_near_box", "slab")


def test_goal_inside_the_padding_is_planned(tmp_path):
    """The goal 1.5 mm from a box (the planner's padding is 4 mm): the set-down's end needs an
    IK solution free of real penetration only (the straight set-down is checked exactly). Before,
    every placement IK failed the padded check and the problem had no plan."""
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.motion.rest_contact import clutter_clearance
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig
    from mjx_reorient.world.problem import load_problem

    problem = load_problem(_slab_near_box(tmp_path, 0.0015))
    plan = solve(problem, "anytime", SolverConfig(budget=20.0), model="none")
    assert plan.status == "solved", plan.reason
    report = check_plan(plan, problem)
    assert report.ok, report.errors[:3]
    # the clearance the plan keeps at the goal is the problem's, inside the padding
    from mjx_reorient.motion.sequence import Sequencer

    dist, item = clutter_clearance(Sequencer(problem).checker, problem.goal_pose)
    assert 0.0 < dist < 0.004 and item


def test_start_touching_clutter_has_its_verdict(tmp_path):
    """A start already penetrating a box 0.5 mm: no plan can pass check (the held object may
    touch no clutter); the verdict says so rather than 'not found'."""
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig
    from mjx_reorient.world.problem import load_problem

    path = _slab_near_box(tmp_path, -0.0005)
    data = json.loads(path.read_text())  # swap the ends: the start touches the box
    data["start_pose"], data["goal_pose"] = data["goal_pose"], data["start_pose"]
    path.write_text(json.dumps(data))
    plan = solve(load_problem(path), "anytime", SolverConfig(budget=10.0), model="none")
    assert plan.status == "no_solution"
    assert plan.stats["verdict"] == "start_touches_clutter", plan.reason
    assert plan.reason.startswith("start_touches_clutter") and "0.50 mm" in plan.reason


def test_fewest_poses():
    s = np.array([1, 0, 0, 0, 0], bool)
    g = np.array([0, 0, 0, 0, 1], bool)
    t = np.array([[1, 1, 0, 0, 0], [0, 1, 1, 0, 0], [0, 0, 1, 0, 1], [0, 0, 0, 1, 0]], bool)
    assert fewest_poses(s, g, t)[0] == 3  # S - T0 - T1 - T2 - G
    assert fewest_poses(s, g, t[[0, 2, 3]])[0] is None  # T0 and T2 share nothing
    d, info = fewest_poses(s, g, t[[0, 2, 3]])
    assert (info["s_bases"], info["g_bases"], info["linked"]) == (1, 1, 1)
    assert fewest_poses(s | g, g, t)[0] == 0


def test_screened_chains_are_planning_failures():
    """Chains that the exact pre-filter rejected are failures with their reason, not 'no
    shared grasp' (before: ik_unreachable, turned into no_shared_grasp by the solver)."""
    v = no_plan_verdict(
        None, 4, 5, 0, {"straight lift is blocked": 48}, False, False, n_screened=48
    )
    assert v.code == "planning_failed"
    assert "48 failed the pre-filter" in v.text and "straight lift is blocked" in v.text
    assert no_plan_verdict(None, 4, 5, 0, {}, False, False).code == "ik_unreachable"
    v = no_plan_verdict(None, 4, 5, 0, {}, False, False, touching=("goal", -0.001, "box_1"))
    assert v.code == "goal_touches_clutter" and "1.00 mm" in v.text
