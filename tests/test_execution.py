"""Physics execution of plans: a real friction grasp carries the box to its goal; bad plans fail.

The plans come from the test-only IK builder in ``tests/plan_builders.py``.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from plan_builders import (
    box_problem,
    early_release_steps,
    into_table_steps,
    make_plan,
    pick_place_parts,
    pick_place_steps,
    two_stage_steps,
)

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion.check import check_plan
from mjx_reorient.motion.execution import ExecConfig, ExecResult, execute_plan
from mjx_reorient.motion.plan import Plan, Step
from mjx_reorient.world.problem import Clutter


@pytest.fixture(scope="module")
def problem():
    return box_problem()


@pytest.fixture(scope="module")
def parts(problem):
    return pick_place_parts(problem)


@pytest.fixture(scope="module")
def result(problem, parts) -> ExecResult:
    return execute_plan(make_plan(problem, pick_place_steps(parts)), problem)


def test_valid_plan_succeeds(result, problem):
    assert result.success, result.reason
    assert result.reason == "success"
    assert result.pos_err < 0.01 and result.rot_err < math.radians(10)
    assert not result.arm_hit_obstacle and result.first_hit_time is None
    assert not result.object_dropped
    assert result.final_pose.shape == (7,)
    # The box really moved: it is at the goal, 8 cm from where it started.
    assert np.linalg.norm(result.final_pose[:3] - problem.start_pose[:3]) > 0.07
    assert result.sim_time > 2.0 and result.wall_time > 0
    assert result.unconverged_moves == []
    assert result.failed_rules == [] and result.violations == []
    d = result.to_dict()
    assert d["success"] is True and len(d["final_pose"]) == 7


def test_two_stage_plan_succeeds(problem):
    steps, mid = two_stage_steps(problem)
    res = execute_plan(make_plan(problem, steps, reorientation_poses=[mid]), problem)
    assert res.success, res.reason
    assert not res.object_dropped


def test_object_is_lifted_not_pushed(problem, parts):
    # Execute only up to the top of the lift: the box hangs in the fingers 10 cm over the table.
    steps = pick_place_steps(parts)[:3] + [Step.move(parts["up"], holding=True)]
    res = execute_plan(make_plan(problem, steps), problem, ExecConfig(final_settle=0.5))
    assert not res.object_dropped, res.reason
    assert res.final_pose[2] > problem.start_pose[2] + 0.09


def test_early_release_drops_object(problem, parts):
    res = execute_plan(make_plan(problem, early_release_steps(parts)), problem)
    assert not res.success
    assert res.object_dropped and res.drop_time is not None
    assert "dropped" in res.failed_rules and "not-at-goal" in res.failed_rules
    assert res.pos_err > 0.05
    assert "dropped" in res.reason and "from the goal" in res.reason


def test_path_through_table_hits_obstacle(problem, parts):
    plan = make_plan(problem, into_table_steps(parts))
    assert not check_plan(plan, problem).ok
    res = execute_plan(plan, problem)
    assert res.arm_hit_obstacle and not res.success
    assert res.first_hit_geoms is not None and res.first_hit_geoms[1] == "table"
    assert "finger" in res.first_hit_geoms[0]
    assert res.failed_rules == ["robot-table"]
    assert res.violations[0]["rule"] == "robot-table" and res.violations[0]["geom2"] == "table"
    assert res.first_hit_time is not None and 0 < res.first_hit_time <= res.sim_time
    # The box itself was placed correctly before the arm went into the table.
    assert res.pos_err < 0.01


def test_weak_grasp_slips(problem, parts):
    # Friction-free pads: the squeeze alone cannot lift the box, which slides out of the grasp.
    plan = make_plan(problem, pick_place_steps(parts))
    res = execute_plan(plan, problem, ExecConfig(grip_friction=0.0))
    assert res.object_dropped and not res.success
    assert res.final_pose[2] < problem.start_pose[2] + 0.01


def test_held_object_pushed_through_clutter_fails():
    """A carry whose object (not the hand) sweeps through a clutter box fails in physics."""
    # The box's top (4.6 cm) is above the carried object's bottom (4 cm) and below the pads (5.2 cm).
    box = Clutter(
        pose=np.array([0.5, 0.06, 0.023, 1.0, 0, 0, 0]),
        half_size=(0.05, 0.01, 0.023),
        source={"box": [0.05, 0.01, 0.023]},
    )
    free = box_problem(dy=0.12)
    steps = pick_place_steps(pick_place_parts(free, lift=0.10, carry_dz=0.06))
    assert execute_plan(make_plan(free, steps), free).success  # without the box: fine
    blocked = box_problem(dy=0.12, clutter=(box,))
    plan = make_plan(blocked, steps)
    errs = check_plan(plan, blocked).errors
    assert len(errs) == 1 and "carried object touches clutter" in errs[0], errs
    res = execute_plan(plan, blocked)
    assert not res.success
    assert res.failed_rules[0] == "object-clutter", res.reason
    assert not res.arm_hit_obstacle
    first = res.violations[0]
    assert first["geom1"].startswith("object") and first["geom2"] == "clutter_0_box"


def test_no_solution_plan_fails_fast(problem):
    plan = Plan(
        status="no_solution",
        reason="no grasp",
        start_pose=problem.start_pose,
        goal_pose=problem.goal_pose,
    )
    res = execute_plan(plan, problem)
    assert not res.success and res.sim_time == 0.0 and "no grasp" in res.reason
    assert res.failed_rules == ["no-solution"]


def test_config_validation():
    with pytest.raises(InvalidConfig, match="max_joint_speed"):
        ExecConfig(max_joint_speed=0.0)
    with pytest.raises(InvalidConfig, match="timestep"):
        ExecConfig(timestep=0.1)


@pytest.mark.skipif(
    not os.environ.get("MUJOCO_GL"),
    reason="rendering needs MUJOCO_GL set before mujoco is imported",
)
def test_keyframes_written(problem, parts, tmp_path):
    pytest.importorskip("PIL")
    plan = make_plan(problem, pick_place_steps(parts))
    try:
        res = execute_plan(
            plan,
            problem,
            ExecConfig(video_size=(64, 48), final_settle=0.1),
            video=tmp_path / "run.mp4",
        )
    except Exception as e:  # no OpenGL here
        pytest.skip(f"rendering unavailable: {e}")
    assert res.success and res.video is not None
    out = tmp_path / "run.mp4"
    assert out.is_file() or len(list((tmp_path / "run").glob("*.png"))) == len(plan.steps) + 2
