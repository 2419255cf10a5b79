"""Tests of the MuJoCo C collision checker."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjx_reorient.errors import InvalidConfig, InvalidPose
from mjx_reorient.geometry import invert, matrix_to_pose
from mjx_reorient.motion.collision import CollisionChecker, bisection_order
from mjx_reorient.world import robot
from mjx_reorient.world.problem import SampleConfig, sample_problem
from mjx_reorient.world.scene import Scene

# hand pointing down above the table, and the same arm lowered by about 9 cm
Q_HIGH = np.array([0.0, 0.2, 0.0, -2.2, 0.0, 2.4, 0.785])
Q_LOW = np.array([0.0, 0.45, 0.0, -2.05, 0.0, 2.5, 0.785])


@pytest.fixture(scope="module")
def cluttered():
    scene = Scene(sample_problem(3))
    return scene, CollisionChecker(scene)


@pytest.fixture(scope="module")
def empty_scene():
    return Scene(sample_problem(0, SampleConfig(n_clutter=0)))


def _random_q(rng, n):
    return rng.uniform(robot.JOINT_LOWER, robot.JOINT_UPPER, size=(n, 7))


def test_bisection_order_is_a_permutation_far_end_first():
    for n in (1, 2, 3, 7, 16, 33):
        order = bisection_order(n)
        assert sorted(order) == list(range(1, n + 1))
        assert order[0] == n
    assert bisection_order(8)[:2] == (8, 4)


def test_home_is_valid_and_has_clearance(cluttered):
    _, checker = cluttered
    assert checker.is_valid(robot.HOME_Q)
    report = checker.min_distance(robot.HOME_Q)
    assert report.distance > checker.padding and report.penetration == 0.0


def test_robot_contacts_agree_with_the_scene_model(cluttered):
    """Same verdict as MuJoCo on the untouched scene model (its exclusions and parent filter)."""
    scene, _ = cluttered
    checker = CollisionChecker(scene, padding=0.0)
    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[:] = scene.data.qpos
    robot_geom = np.zeros(m.ngeom, dtype=bool)
    robot_geom[scene.robot_geoms] = True
    rng = np.random.default_rng(0)
    verdicts = []
    for q in _random_q(rng, 400):
        d.qpos[scene.arm_qpos] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        g = d.contact.geom[: d.ncon]
        # robot/robot and robot/world contacts; the object's own rest contact is not a collision
        ref = bool(np.any(robot_geom[g[:, 0]] | robot_geom[g[:, 1]])) if d.ncon else False
        verdicts.append((checker.is_valid(q), not ref))
    ours, theirs = np.array(verdicts).T
    np.testing.assert_array_equal(ours, theirs)
    assert 0.2 < ours.mean() < 0.98  # both kinds occur


def test_hand_below_the_table_top_is_invalid(cluttered):
    scene, checker = cluttered
    table = scene.problem.table
    rng = np.random.default_rng(1)
    n_below = 0
    for q in _random_q(rng, 3000):
        t = checker.tcp_pose(q)
        if t[2, 3] < table.height - 0.02 and table.contains_xy(t[:2, 3], margin=0.05):
            n_below += 1
            assert not checker.is_valid(q)
    assert n_below > 10


def test_batch_matches_single_checks(cluttered):
    _, checker = cluttered
    rng = np.random.default_rng(2)
    qs = _random_q(rng, 300)
    qs[5] = robot.JOINT_UPPER + 0.1  # out of limits: invalid
    single = np.array([checker.is_valid(q) for q in qs])
    assert not single[5]
    for use_batch in (False, True):
        checker.use_batch = use_batch
        np.testing.assert_array_equal(checker.is_valid_batch(qs), single)
    checker.use_batch = False


def test_padding_rejects_near_misses(cluttered):
    """Along a motion into collision, the last configurations before contact are within padding."""
    scene, _ = cluttered
    bare = CollisionChecker(scene, padding=0.0)
    padded = CollisionChecker(scene, padding=0.004)
    rng = np.random.default_rng(3)
    qs = _random_q(rng, 400)
    near = 0
    for qa, qb in zip(qs[:-1], qs[1:], strict=True):
        if not bare.is_valid(qa) or bare.is_valid(qb):
            continue
        lo, hi = 0.0, 1.0  # bisect to the first contact of the bare geometry
        for _ in range(30):
            mid = (lo + hi) / 2
            if bare.is_valid(qa + mid * (qb - qa)):
                lo = mid
            else:
                hi = mid
        q_near = qa + lo * (qb - qa)
        d = bare.min_distance(q_near).distance
        assert 0.0 <= d < 0.004
        assert bare.is_valid(q_near) and not padded.is_valid(q_near)
        # the exact (ground-truth) check ignores the padding
        assert padded.is_valid(q_near, exact=True)
        assert padded.is_valid_batch(np.stack([q_near, q_near]), exact=True).all()
        assert padded.check_path(q_near[None]) and not padded.check_path(q_near[None], exact=False)
        near += 1
        if near >= 5:
            break
    assert near >= 5
    # padding only removes configurations
    for q in qs:
        assert not padded.is_valid(q) or bare.is_valid(q)


def test_check_motion_and_dense_path(cluttered):
    scene, checker = cluttered
    # a straight motion from above the table, through it and out below is blocked
    qa = Q_HIGH
    qb = Q_HIGH.copy()
    qb[1] = 1.7  # shoulder folds the arm far forward and down through the table top
    assert checker.is_valid(qa)
    assert not checker.check_motion(qa, qb, 0.01)
    assert not checker.check_path(np.stack([qa, qb]))
    assert checker.first_collision(np.stack([qa, qb])) is not None
    assert checker.check_motion(qa, qa + 0.01, 0.01)
    assert checker.check_path(qa[None])


def test_stats_count_checks(cluttered):
    _, checker = cluttered
    checker.reset_stats()
    checker.is_valid(robot.HOME_Q)
    checker.is_valid_batch(np.stack([robot.HOME_Q] * 4))
    checker.check_motion(robot.HOME_Q, robot.HOME_Q + 0.1, 0.01)
    s = checker.stats
    assert s.n_batch_calls == 1 and s.n_motions == 1
    # 1 + 4 + (start + ceil(0.2646 / 0.01) = 27 points)
    assert s.n_checks == 1 + 4 + 1 + 27
    assert s.to_dict()["n_checks"] == s.n_checks


def _attachment_at(checker, q, world_object: np.ndarray) -> np.ndarray:
    return invert(checker.tcp_pose(q)) @ world_object


def _object_low_point(obj) -> float:
    return float(min(np.asarray(h.vertices)[:, 2].min() for h in obj.hulls))


def test_held_object_pushed_into_the_table_is_invalid(empty_scene):
    checker = CollisionChecker(empty_scene)
    table = empty_scene.problem.table
    assert checker.is_valid(Q_HIGH) and checker.is_valid(Q_LOW)
    t_high, t_low = checker.tcp_pose(Q_HIGH), checker.tcp_pose(Q_LOW)
    assert t_high[2, 3] - t_low[2, 3] > 0.06
    # the object hangs upright 3 cm above the table at Q_HIGH, under the tcp
    low = _object_low_point(empty_scene.problem.obj)
    t_wo = np.eye(4)
    t_wo[:3, 3] = [t_high[0, 3], t_high[1, 3], table.height - low + 0.03]
    checker.set_attached(_attachment_at(checker, Q_HIGH, t_wo), finger_opening=0.0)
    assert checker.holding
    assert checker.is_valid(Q_HIGH)
    held = checker.held_object_pose(Q_LOW)
    assert held[2, 3] + low < table.height - 0.02  # lowered into the table
    assert not checker.is_valid(Q_LOW)
    report = checker.min_distance(Q_LOW)
    assert report.penetration > 0.02
    assert {report.geom1, report.geom2} & {"table"}
    assert any(g.startswith("held_") for g in (report.geom1, report.geom2))
    assert not checker.check_motion(Q_HIGH, Q_LOW, 0.01)
    # tolerated table contact does not excuse 2 cm of penetration
    checker.set_allow_table_contact(True)
    assert not checker.is_valid(Q_LOW)
    checker.release()
    assert checker.is_valid(Q_LOW)


def test_table_contact_tolerance_for_lift_off(empty_scene):
    checker = CollisionChecker(empty_scene, table_tolerance=0.003)
    table = empty_scene.problem.table
    low = _object_low_point(empty_scene.problem.obj)
    t_high = checker.tcp_pose(Q_HIGH)

    def attach(gap, allow):
        t_wo = np.eye(4)
        t_wo[:3, 3] = [t_high[0, 3], t_high[1, 3], table.height - low + gap]
        checker.set_attached(_attachment_at(checker, Q_HIGH, t_wo), 0.0, allow_table_contact=allow)
        return checker.is_valid(Q_HIGH), checker.is_valid_batch(np.stack([Q_HIGH] * 3)).all()

    assert attach(0.010, False) == (True, True)
    assert attach(0.002, False) == (False, False)  # within the padding
    assert attach(-0.001, False) == (False, False)
    assert attach(-0.001, True) == (True, True)  # resting on the table: tolerated
    assert attach(0.002, True) == (True, True)
    assert attach(-0.006, True) == (False, False)  # deeper than the tolerance
    checker.release()


def test_free_object_is_an_obstacle_and_held_one_spares_only_the_pads(empty_scene):
    """An object between the closed pads is held; free it collides; in the palm it never fits."""
    checker = CollisionChecker(empty_scene)
    t_tcp = checker.tcp_pose(Q_HIGH)
    # the object (a pyramid, base towards the palm) centred on the tcp, overlapping the pads
    t_tcp_obj = np.eye(4)
    checker.set_attached(t_tcp_obj, finger_opening=0.02)
    assert checker.attach_distance > 0.01  # 1.7 cm from the palm
    assert checker.is_valid(Q_HIGH) and checker.is_valid(Q_HIGH, exact=True)
    pose = matrix_to_pose(t_tcp @ t_tcp_obj)
    checker.release(object_pose=pose)
    assert not checker.holding
    assert not checker.is_valid(Q_HIGH)
    names = {n for c in checker.contacts(Q_HIGH) for n in (c.geom1, c.geom2)}
    assert any(n.startswith("object_col") for n in names)
    assert any("finger" in n for n in names)
    assert not any(n.startswith("held_") for n in names)
    # 3 cm towards the palm: the held object overlaps the palm, which no motion can fix
    t_tcp_obj[2, 3] = -0.03
    checker.set_attached(t_tcp_obj, finger_opening=0.02)
    assert checker.attach_distance < -0.01
    assert not checker.is_valid(Q_HIGH) and not checker.is_valid(Q_HIGH, exact=True)
    assert not checker.is_valid_batch(np.stack([Q_HIGH, Q_LOW])).any()
    checker.release()
    assert checker.attach_distance == np.inf


def test_held_object_hits_clutter(cluttered):
    scene, _ = cluttered
    checker = CollisionChecker(scene)
    box = next(c for c in scene.problem.clutter if c.half_size is not None)
    q = robot.HOME_Q
    # attach the object so that at HOME_Q it sits exactly where a clutter box is
    t_wo = np.eye(4)
    t_wo[:3, 3] = box.pose[:3]
    checker.set_attached(_attachment_at(checker, q, t_wo), 0.0)
    assert not checker.is_valid(q)
    names = {n for c in checker.contacts(q) for n in (c.geom1, c.geom2)}
    assert any(n.startswith("clutter_") for n in names)
    checker.release()


def test_bad_inputs_raise_project_errors(cluttered):
    scene, checker = cluttered
    with pytest.raises(InvalidConfig, match="7 finite"):
        checker.is_valid(np.zeros(6))
    with pytest.raises(InvalidConfig, match="7 finite"):
        checker.is_valid(np.full(7, np.nan))
    with pytest.raises(InvalidConfig, match=r"\(B, 7\)"):
        checker.is_valid_batch(np.zeros((3, 6)))
    with pytest.raises(InvalidConfig, match="resolution"):
        checker.check_motion(robot.HOME_Q, robot.HOME_Q, 0.0)
    with pytest.raises(InvalidConfig, match="finger_opening"):
        checker.set_finger_opening(0.2)
    with pytest.raises(InvalidPose, match="rigid"):
        checker.set_attached(np.ones((4, 4)), 0.0)
    with pytest.raises(InvalidPose):
        checker.set_object_pose([0, 0, 0, 2, 0, 0, 0])
    with pytest.raises(InvalidConfig, match="padding"):
        CollisionChecker(scene, padding=-1.0)
    with pytest.raises(InvalidConfig, match="no object is attached"):
        checker.held_object_pose(robot.HOME_Q)
