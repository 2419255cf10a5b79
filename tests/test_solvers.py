"""The exhaustive solver end to end: direct placement, a flip that needs a reorientation, and an
unreachable goal. Plans must pass the kinematic check and physics execution."""

from __future__ import annotations

import numpy as np
import pytest
from problem_files import BOX, box_problem_file, tower_clutter, yaw_quat

from mjx_reorient.motion.check import check_plan
from mjx_reorient.motion.execution import ExecConfig, execute_plan
from mjx_reorient.motion.grasps import GraspConfig
from mjx_reorient.motion.plan import load_plan, save_plan
from mjx_reorient.search.solvers import SolverConfig, solve_es
from mjx_reorient.world.problem import load_problem


def _problem(tmp_path, start, goal, clutter=()):
    tower = tower_clutter()
    path = box_problem_file(tmp_path, BOX, start, goal, [tower, *clutter], scale=1.0)
    return load_problem(path)


@pytest.fixture(scope="module")
def direct(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("direct")
    h = BOX[2] / 2
    prob = _problem(tmp, [0.5, 0.15, h, *yaw_quat(0.3)], [0.5, -0.15, h, *yaw_quat(-0.4)])
    plan = solve_es(prob, SolverConfig(budget=60, max_grasps=3))
    return tmp, prob, plan


@pytest.fixture(scope="module")
def flip(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("flip")
    h = BOX[2] / 2
    # Goal: the same box upside down (180 deg about its long x axis).
    prob = _problem(tmp, [0.5, 0.1, h, *yaw_quat(0.2)], [0.5, -0.15, h, 0.0, 1.0, 0.0, 0.0])
    plan = solve_es(prob, SolverConfig(budget=120, max_grasps=3))
    return tmp, prob, plan


def _check_and_execute(tmp, prob, plan):
    path = save_plan(plan, tmp / "plan.json", prob)
    plan2, prob2 = load_plan(path)
    report = check_plan(plan2, prob2)
    assert report.ok, report.errors[:5]
    res = execute_plan(plan2, prob2, ExecConfig())
    assert res.success, res.reason
    assert res.pos_err < 0.01 and res.rot_err < np.radians(10)


def test_direct_placement(direct):
    tmp, prob, plan = direct
    assert plan.status == "solved", plan.reason
    assert len(plan.reorientation_poses) == 0
    kinds = [s.kind for s in plan.steps]
    assert kinds.count("grasp") == 1 and kinds.count("release") == 1
    assert plan.cost > 0 and plan.anytime[-1][1] == pytest.approx(plan.cost)
    _check_and_execute(tmp, prob, plan)


def test_flip_needs_one_reorientation(flip):
    tmp, prob, plan = flip
    assert plan.status == "solved", plan.reason
    assert len(plan.reorientation_poses) == 1
    kinds = [s.kind for s in plan.steps]
    assert kinds.count("grasp") == 2 and kinds.count("release") == 2
    _check_and_execute(tmp, prob, plan)


def _walls(x, y, gap=0.003):
    """Four 12 cm walls ``gap`` [m] around the test box at (x, y), yaw 0: no finger fits."""
    hx, hy = BOX[0] / 2, BOX[1] / 2
    t = 0.005
    return [
        {"box": [hx, t, 0.06], "pose": [x, y + hy + gap + t, 0.06, 1, 0, 0, 0]},
        {"box": [hx, t, 0.06], "pose": [x, y - hy - gap - t, 0.06, 1, 0, 0, 0]},
        {"box": [t, hy + 0.01, 0.06], "pose": [x + hx + gap + t, y, 0.06, 1, 0, 0, 0]},
        {"box": [t, hy + 0.01, 0.06], "pose": [x - hx - gap - t, y, 0.06, 1, 0, 0, 0]},
    ]


@pytest.mark.parametrize("where", ["start", "goal"])
def test_walled_in_pose_is_no_grasp_at_that_pose(tmp_path, where):
    h = BOX[2] / 2
    start, goal = [0.5, 0.15, h, 1, 0, 0, 0], [0.5, -0.15, h, 1, 0, 0, 0]
    walled = start if where == "start" else goal
    prob = _problem(tmp_path, start, goal, clutter=_walls(walled[0], walled[1]))
    plan = solve_es(prob, SolverConfig(budget=20, max_grasps=2))
    assert plan.status == "no_solution"
    assert plan.stats["failures_by_kind"] == {f"no_grasp_at_{where}": 1}
    assert f"no collision-free grasp at the {where} pose" in plan.reason
    assert plan.stats[f"n_usable_at_{where}"] == 0
    other = "goal" if where == "start" else "start"
    assert plan.stats[f"n_usable_at_{other}"] > 0


def test_budget_out_is_named(tmp_path):
    h = BOX[2] / 2
    prob = _problem(tmp_path, [0.5, 0.15, h, *yaw_quat(0.3)], [0.5, -0.15, h, *yaw_quat(-0.4)])
    plan = solve_es(prob, SolverConfig(budget=1e-3, max_grasps=2))
    assert plan.status == "no_solution"
    assert plan.stats["failures_by_kind"].get("budget_exhausted") == 1
    assert plan.stats["budget_exhausted"] is True
    assert "budget exhausted" in plan.reason


def test_flip_counts_the_direct_pair_as_sharing_no_grasp(flip):
    """Upside down, no grasp from above at the start comes from above at the goal."""
    _, _, plan = flip
    assert plan.stats["failures_by_kind"].get("no_shared_grasp", 0) >= 1


def test_unreachable_goal_is_no_solution(tmp_path):
    h = BOX[2] / 2
    # The table corner, 1.1 m from the base: beyond the Panda's reach.
    prob = _problem(tmp_path, [0.5, 0.1, h, 1, 0, 0, 0], [0.85, 0.55, h, 1, 0, 0, 0])
    # Fewer grasps, so that the direct pair's IK search ends well inside the budget.
    few = GraspConfig(n_surface_samples=150, hand_margin=0.005, pregrasp_distance=0.08)
    plan = solve_es(prob, SolverConfig(budget=20, max_grasps=2, grasps=few))
    assert plan.status == "no_solution"
    assert plan.reason
    kinds = plan.stats["failures_by_kind"]
    assert kinds.get("ik_unreachable", 0) >= 1 and "planning_failed" not in kinds
    assert "no collision-free IK" in plan.reason
    path = save_plan(plan, tmp_path / "none.json", prob)
    plan2, prob2 = load_plan(path)
    assert plan2.status == "no_solution" and check_plan(plan2, prob2).ok
