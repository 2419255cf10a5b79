"""The straight pieces' collision checks of batch/segment_checks.py (issue 15 item 2, session 8)."""

from __future__ import annotations

import numpy as np

from mjx_reorient.batch import segment_checks as sc
from mjx_reorient.batch import segment_features as sf
from mjx_reorient.geometry import pose_to_matrix
from mjx_reorient.world import robot
from mjx_reorient.world.problem import SampleConfig, sample_problem


def _segments(prob, n=4):
    """n free segments from home to a tcp 0.5 m in front of the base, pointing down."""
    t = np.eye(4)
    t[:3, :3] = np.diag([1.0, -1.0, -1.0])
    t[:3, 3] = [0.5, 0.0, 0.25]
    goal = np.repeat(t[None], n, axis=0)
    home = robot.dh_forward_kinematics(robot.HOME_Q, "tcp")
    obj = pose_to_matrix(np.asarray(prob.start_pose, float)[None]).repeat(n, axis=0)
    return sf.Segments(
        start_tcp=np.repeat(home[None], n, axis=0),
        goal_tcp=goal,
        carrying=np.zeros(n, bool),
        retreat_first=np.zeros(n, bool),
        final_retreat=np.zeros(n, bool),
        obj_start=obj,
        width=np.full(n, 0.04),
    )


def test_goal_in_the_table_is_flagged_and_a_free_one_is_not():
    prob = sample_problem(90_123, SampleConfig(n_clutter=0))
    ck = sc.scene_checker(prob)
    seg = _segments(prob, 2)
    x, q_s, q_g = sc.check_features(ck, seg, return_q=True)
    assert x.shape == (2, len(sc.CHECK_NAMES))
    assert np.allclose(q_s, robot.HOME_Q)  # a segment from home starts there
    # the features' own goal IK: the hand 25 cm above an empty table is free
    assert x[0, sc.CHECK_NAMES.index("goal_valid")] == 1.0
    # the same segment with a goal configuration that folds the arm into the table
    bad = np.array(robot.HOME_Q, float).copy()
    bad[1], bad[3] = 1.7, -0.1
    qg = np.stack([q_g[0], bad])
    y = sc.check_features(ck, seg, q_goal=qg)
    assert y[0, sc.CHECK_NAMES.index("goal_valid")] == 1.0
    assert y[1, sc.CHECK_NAMES.index("goal_valid")] == 0.0
    assert y[1, sc.CHECK_NAMES.index("last_hits")] > 0.0
    assert not ck.holding


def test_carries_are_checked_holding_and_the_checker_is_released():
    prob = sample_problem(90_124, SampleConfig(n_clutter=2))
    ck = sc.scene_checker(prob)
    seg = _segments(prob, 3)
    obj = pose_to_matrix(np.asarray(prob.start_pose, float)[None])[0]
    carry = sf.Segments(
        start_tcp=seg.goal_tcp,
        goal_tcp=seg.goal_tcp.copy(),
        carrying=np.ones(3, bool),
        retreat_first=np.zeros(3, bool),
        final_retreat=np.array([True, False, False]),
        obj_start=np.repeat(obj[None], 3, axis=0),
        width=np.full(3, 0.04),
    )
    x = sc.check_features(ck, carry)
    assert np.all((x[:, :9] >= 0.0) & (x[:, :9] <= 1.0))
    # placing where it was picked: the placement is the start configuration
    assert np.all(x[:, sc.CHECK_NAMES.index("place_joint_dist")] < 0.05)
    assert not ck.holding
