"""Tests of OMPL planning with the MuJoCo C collision checker."""

from __future__ import annotations

import dataclasses
import json
import time

import numpy as np
import pytest

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import invert
from mjx_reorient.motion import costs
from mjx_reorient.motion.collision import CollisionChecker
from mjx_reorient.motion.planning import STATUSES, PlannerConfig, plan_path
from mjx_reorient.world import robot
from mjx_reorient.world.problem import Clutter, SampleConfig, sample_problem, validate_problem
from mjx_reorient.world.scene import Scene

# the arm reaching low to the left and to the right of a tall box in front of the robot
Q_LEFT = np.array([0.7, 0.5, 0.0, -2.0, 0.0, 2.5, 0.785])
Q_RIGHT = np.array([-0.7, 0.5, 0.0, -2.0, 0.0, 2.5, 0.785])


@pytest.fixture(scope="module")
def wall_checker():
    """A scene whose only clutter is a 60 cm tall box between Q_LEFT and Q_RIGHT."""
    base = sample_problem(0, SampleConfig(n_clutter=0))
    box = Clutter(
        pose=np.array([0.5, 0.0, base.table.height + 0.3, 1.0, 0.0, 0.0, 0.0]),
        half_size=(0.04, 0.04, 0.3),
        source={"box": [0.04, 0.04, 0.3]},
    )
    problem = dataclasses.replace(base, clutter=(box,))
    validate_problem(problem)
    return CollisionChecker(Scene(problem))


@pytest.fixture(scope="module")
def cluttered_checker():
    return CollisionChecker(Scene(sample_problem(5)))


def _low_configs(checker, rng, n):
    """Valid configurations with the tcp 2-20 cm over the table, hand pointing down."""
    out = []
    while len(out) < n:
        q = rng.uniform(robot.JOINT_LOWER, robot.JOINT_UPPER)
        t = checker.tcp_pose(q)
        if 0.02 < t[2, 3] < 0.2 and t[2, 2] < -0.5 and checker.is_valid(q):
            out.append(q)
    return out


def _check_result(checker, result, q_start, q_goal):
    assert result.success and result.status == "solved"
    path = result.path
    assert path.shape[1] == 7
    np.testing.assert_array_equal(path[0], q_start)
    np.testing.assert_array_equal(path[-1], q_goal)
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert steps.max() <= costs.RESAMPLE_STEP + 1e-9
    assert result.path_len == len(path)
    assert result.cost == pytest.approx(costs.path_cost(path))
    assert result.cost == pytest.approx(costs.COST_PER_WAYPOINT * len(path))
    assert checker.check_path(path, 0.01)  # ground truth: dense check


def test_straight_line_when_free(wall_checker):
    qa = Q_LEFT
    qb = Q_LEFT + np.array([0.2, -0.1, 0.1, 0.1, 0.0, 0.0, 0.3])
    r = plan_path(wall_checker, qa, qb)
    _check_result(wall_checker, r, qa, qb)
    assert r.straight_line and r.attempts == 0
    assert len(r.raw_path) == 2
    assert r.path_len == costs.path_len(np.stack([qa, qb]))


@pytest.mark.parametrize("planner", ["rrtconnect", "rrt"])
def test_detour_around_a_tall_box(wall_checker, planner):
    assert wall_checker.is_valid(Q_LEFT) and wall_checker.is_valid(Q_RIGHT)
    assert not wall_checker.check_motion(Q_LEFT, Q_RIGHT, 0.01)  # the straight line hits the box
    r = plan_path(wall_checker, Q_LEFT, Q_RIGHT, PlannerConfig(planner=planner, seed=1))
    _check_result(wall_checker, r, Q_LEFT, Q_RIGHT)
    assert not r.straight_line and r.attempts >= 1
    assert len(r.raw_path) >= 3
    assert r.cost > costs.path_cost(np.stack([Q_LEFT, Q_RIGHT]))
    assert r.n_checks > 0 and r.solve_time > 0 and r.total_time >= r.solve_time


def test_same_seed_same_path(wall_checker):
    cfg = PlannerConfig(seed=7)
    a = plan_path(wall_checker, Q_LEFT, Q_RIGHT, cfg)
    b = plan_path(wall_checker, Q_LEFT, Q_RIGHT, cfg)
    np.testing.assert_array_equal(a.raw_path, b.raw_path)
    assert a.cost == b.cost and a.n_checks == b.n_checks
    others = [
        plan_path(wall_checker, Q_LEFT, Q_RIGHT, PlannerConfig(seed=s)).raw_path for s in (8, 9, 10)
    ]
    assert any(o.shape != a.raw_path.shape or not np.array_equal(o, a.raw_path) for o in others)


def test_planned_paths_in_a_cluttered_scene_pass_the_dense_check(cluttered_checker):
    rng = np.random.default_rng(0)
    qs = _low_configs(cluttered_checker, rng, 12)
    searched = 0
    for i in range(0, len(qs), 2):
        r = plan_path(cluttered_checker, qs[i], qs[i + 1], PlannerConfig(seed=i))
        _check_result(cluttered_checker, r, qs[i], qs[i + 1])
        searched += not r.straight_line
    assert searched >= 1


def test_dense_check_catches_coarse_motions_and_repairs(wall_checker):
    """A 1 rad check step without padding jumps over the box; no colliding path is returned."""
    bare = CollisionChecker(wall_checker.scene, padding=0.0)
    coarse = PlannerConfig(resolution=1.0, max_repairs=0, try_straight_line=False, seed=3)
    r = plan_path(bare, Q_LEFT, Q_RIGHT, coarse)
    assert not r.success and r.status == "dense_check_failed"
    assert r.path is None and r.cost == costs.FAIL_COST
    r = plan_path(bare, Q_LEFT, Q_RIGHT, dataclasses.replace(coarse, max_repairs=4))
    assert r.success and r.attempts > 1
    assert bare.check_path(r.path, 0.01)


def test_goal_in_collision_fails_fast(wall_checker):
    q_bad = Q_LEFT.copy()
    q_bad[1] = 1.7  # folded forward through the table
    assert not wall_checker.is_valid(q_bad)
    t = time.perf_counter()
    r = plan_path(wall_checker, Q_LEFT, q_bad, PlannerConfig(time_limit=5.0))
    assert time.perf_counter() - t < 0.1
    assert not r.success and r.status == "goal_in_collision"
    assert r.path is None and r.raw_path is None
    assert r.cost == costs.FAIL_COST and r.path_len == 0
    r = plan_path(wall_checker, q_bad, Q_LEFT)
    assert r.status == "start_in_collision" and r.cost == costs.FAIL_COST
    r = plan_path(wall_checker, Q_LEFT, robot.JOINT_UPPER + 0.1)
    assert r.status == "goal_out_of_limits"
    assert all(s in STATUSES for s in ("solved", "timeout", "dense_check_failed"))


def test_holding_plans_keep_the_object_out_of_the_table(wall_checker):
    checker = wall_checker
    table = checker.scene.problem.table
    obj = checker.scene.problem.obj
    low = float(min(np.asarray(h.vertices)[:, 2].min() for h in obj.hulls))
    t_left = checker.tcp_pose(Q_LEFT)
    t_wo = np.eye(4)  # upright, 2 cm above the table under the tcp at Q_LEFT
    t_wo[:3, 3] = [t_left[0, 3], t_left[1, 3], table.height - low + 0.02]
    checker.set_attached(invert(t_left) @ t_wo, finger_opening=0.0)
    try:
        q_down = Q_LEFT.copy()
        q_down[1] += 0.25  # lowers the hand: the held object would enter the table
        assert checker.held_object_pose(q_down)[2, 3] + low < table.height
        r = plan_path(checker, Q_LEFT, q_down)
        assert r.status == "goal_in_collision"
        r = plan_path(checker, Q_LEFT, Q_RIGHT, PlannerConfig(seed=2))
        _check_result(checker, r, Q_LEFT, Q_RIGHT)
        for q in r.path:
            assert checker.held_object_pose(q)[2, 3] + low > table.height - 1e-3
    finally:
        checker.release()


def test_result_to_dict_is_json_ready(wall_checker):
    r = plan_path(wall_checker, Q_LEFT, Q_RIGHT, PlannerConfig(seed=1))
    d = r.to_dict()
    assert "path" not in d and d["status"] == "solved" and d["cost"] == r.cost
    d = r.to_dict(with_paths=True)
    assert np.allclose(d["path"], r.path)
    json.dumps(d)


def test_config_validation():
    with pytest.raises(InvalidConfig, match="valid planners"):
        PlannerConfig(planner="prm")
    with pytest.raises(InvalidConfig, match="time_limit"):
        PlannerConfig(time_limit=0)
    with pytest.raises(InvalidConfig, match="goal_bias"):
        PlannerConfig(goal_bias=1.5)
    with pytest.raises(InvalidConfig, match="seed"):
        PlannerConfig(seed=-1)


def test_bad_query_raises(wall_checker):
    with pytest.raises(InvalidConfig, match="q_start"):
        plan_path(wall_checker, np.zeros(3), Q_LEFT)
    with pytest.raises(InvalidConfig, match="q_goal"):
        plan_path(wall_checker, Q_LEFT, [np.nan] * 7)
