"""Issue 17 item 5 (session 7): the guarded set-down of physics execution.

The box's start pose is 4 mm above the table, as a start that is not quite at rest: it settles
onto the table before the grasp, so the hand holds it 4 mm lower than the plan assumed, and the
plan's set-down (to the goal at rest) drives it 4 mm into the table with the arm's stiffness.
Guarded (``set_down_force``), the set-down stops once the table carries the box and the release
lets go there. Real MuJoCo physics, friction only.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from plan_builders import box_problem, make_plan, pick_place_parts, pick_place_steps
from test_execution_grip import _run

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion.execution import ExecConfig
from mjx_reorient.motion.trajectory import time_plan

LOW = 0.004  # [m] how much lower in the hand than planned the box ends up


@pytest.fixture(scope="module")
def low_in_hand():
    p = box_problem()
    start = p.start_pose.copy()
    start[2] += LOW
    q = dataclasses.replace(p, start_pose=start)
    return q, make_plan(q, pick_place_steps(pick_place_parts(q)))


def test_unguarded_set_down_presses_the_box_into_the_table(low_in_hand):
    problem, plan = low_in_hand
    res, _, _, deep = _run(plan, problem, ExecConfig(set_down_force=None))
    assert not res.success and "object-table" in res.failed_rules, res.reason
    assert deep > 3e-3 and res.set_down_stops == []


def test_guarded_set_down_stops_on_the_table(low_in_hand):
    problem, plan = low_in_hand
    res, slip, _, depth = _run(plan, problem, ExecConfig())
    assert res.success, res.reason
    assert depth < 1.5e-3, depth
    assert slip < 1e-3, slip
    (stop,) = res.set_down_stops  # one set-down, stopped by the table's force
    assert 20.0 < stop["force"] < 60.0, stop
    # the box stopped about LOW before the plan's last waypoint, at its resting height
    assert abs(stop["z"] - problem.goal_pose[2]) < 1.5e-3, stop


def test_guarded_set_down_on_a_timed_trajectory(low_in_hand):
    problem, plan = low_in_hand
    traj = time_plan(plan.steps, problem.robot_q)
    res, _, _, depth = _run(plan, problem, ExecConfig(), trajectory=traj)
    assert res.success and len(res.set_down_stops) == 1, res.reason
    assert depth < 1.5e-3, depth
    bad, _, _, deep = _run(plan, problem, ExecConfig(set_down_force=None), trajectory=traj)
    assert not bad.success and deep > 3e-3, (bad.reason, deep)


def test_set_down_at_rest_is_unchanged():
    """A box grasped where the plan assumed is set down as before: any stop is within a
    millimetre of the plan's last waypoint."""
    p = box_problem()
    plan = make_plan(p, pick_place_steps(pick_place_parts(p)))
    res, _, _, depth = _run(plan, p, ExecConfig())
    off, _, _, depth_off = _run(plan, p, ExecConfig(set_down_force=None))
    assert res.success and off.success, (res.reason, off.reason)
    assert np.linalg.norm(res.final_pose[:3] - off.final_pose[:3]) < 1e-3
    assert depth <= depth_off + 1e-4


def test_set_down_force_validated():
    for bad in (0.0, -1.0, float("nan"), "10"):
        with pytest.raises(InvalidConfig, match="set_down_force"):
            ExecConfig(set_down_force=bad)
