"""The contact policy: roles, pair rules per gripper state, bits, and the consumers' agreement."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import invert
from mjx_reorient.motion.check import PlanChecker
from mjx_reorient.motion.collision import CollisionChecker
from mjx_reorient.motion.contacts import (
    CLUTTER,
    LINK,
    OBJECT,
    PAD,
    PALM,
    ROLES,
    TABLE,
    ContactPolicy,
    ContactState,
    contact_bits,
    role_table,
)
from mjx_reorient.world import robot
from mjx_reorient.world.problem import sample_problem
from mjx_reorient.world.scene import Scene

FREE, HOLDING, ON_TABLE = ContactState.FREE, ContactState.HOLDING, ContactState.HOLDING_ON_TABLE


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene(sample_problem(3))


@pytest.fixture(scope="module")
def policy(scene) -> ContactPolicy:
    return ContactPolicy(scene)


def _geom(scene, name: str) -> int:
    g = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_GEOM, name)
    assert g >= 0, name
    return g


def test_roles(scene, policy):
    r = policy.roles
    assert r[scene.table_geom] == TABLE
    assert set(r[scene.clutter_geoms]) == {CLUTTER} and len(scene.clutter_geoms) == 5
    assert set(r[scene.object_geoms]) == {OBJECT}
    assert (
        r[_geom(scene, "left_finger_col0")] == PAD and r[_geom(scene, "right_finger_col0")] == PAD
    )
    assert r[_geom(scene, "hand_col0")] == PALM
    assert r[_geom(scene, "link7_col0")] == LINK and r[_geom(scene, "link0_col0")] == LINK
    assert policy.pads == ([_geom(scene, "left_finger_col0")], [_geom(scene, "right_finger_col0")])
    # visual geoms have no role
    assert (r == 0).sum() == scene.model.ngeom - len(scene.robot_geoms) - 1 - 5 - len(
        scene.object_geoms
    )


def test_pair_rules(scene, policy):
    obj = int(scene.object_geoms[0])
    clutter = int(scene.clutter_geoms[0])
    table = scene.table_geom
    pad, palm = _geom(scene, "left_finger_col0"), _geom(scene, "hand_col0")
    link7, link4, link1 = (_geom(scene, f"link{i}_col0") for i in (7, 4, 1))
    expect = {
        # (geom1, geom2): (FREE, HOLDING), with the rule's name
        (pad, obj): ((True, False), "pad-object"),
        (palm, obj): ((True, True), "robot-object"),
        (link7, obj): ((True, True), "robot-object"),
        (obj, clutter): ((False, True), "object-clutter"),
        (obj, table): ((False, True), "object-table"),
        (pad, table): ((True, True), "robot-table"),
        (link4, clutter): ((True, True), "robot-clutter"),
        (link1, link7): ((True, True), "self-collision"),
        (table, clutter): ((False, False), ""),
    }
    for (a, b), ((free, held), rule) in expect.items():
        for g1, g2 in ((a, b), (b, a)):
            assert policy.counts(g1, g2, FREE) is free, (policy.names[a], policy.names[b])
            assert policy.counts(g1, g2, HOLDING) is held, (policy.names[a], policy.names[b])
        assert policy.rule(a, b) == rule
    # adjacent links are excluded by the model; parent-child welds never collide
    assert not policy.counts(_geom(scene, "link6_col0"), link7, FREE)
    assert not policy.counts(_geom(scene, "link0_col0"), link1, FREE)
    # lifting off / setting down: the object may press into the table up to the tolerance
    assert not policy.counts(obj, table, ON_TABLE, dist=-0.002)
    assert policy.counts(obj, table, ON_TABLE, dist=-0.004)
    assert policy.counts(obj, table, ON_TABLE)  # no distance: counts
    assert policy.counts(obj, clutter, ON_TABLE, dist=-0.0001)
    # vectorised over arrays
    out = policy.counts(np.array([pad, palm]), np.array([obj, obj]), HOLDING)
    assert out.tolist() == [False, True]
    m = policy.pair_mask(HOLDING)
    assert m.shape == (scene.model.ngeom,) * 2 and np.array_equal(m, m.T)
    assert not m.diagonal().any()
    with pytest.raises(InvalidConfig, match="table_tolerance"):
        ContactPolicy(scene, table_tolerance=-1.0)


def test_violations_name_the_rule(scene, policy):
    """The object placed over a clutter box: counted only while holding, described in words."""
    m, d = scene.model, mujoco.MjData(scene.model)
    d.qpos[:] = scene.data.qpos
    box = next(c for c in scene.problem.clutter if c.half_size is not None)
    a = scene.object_qpos
    d.qpos[a : a + 3] = box.pose[:3]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_collision(m, d)
    assert policy.violations(d, FREE) == []
    vs = policy.violations(d, HOLDING)
    assert vs and vs[0].rule == "object-clutter"
    assert policy.roles[vs[0].geom1] == OBJECT and policy.roles[vs[0].geom2] == CLUTTER
    assert [v.dist for v in vs] == sorted(v.dist for v in vs)
    text = policy.describe(vs[0])
    assert text.startswith("carried object touches clutter: the object and clutter 'clutter_")


@settings(max_examples=60, deadline=None)
@given(st.lists(st.booleans(), min_size=21, max_size=21))
def test_contact_bits_make_mujoco_test_exactly_the_table(flags):
    n = len(ROLES)
    iu = np.triu_indices(n - 1)  # role pairs without "none"
    table = np.zeros((n, n), dtype=bool)
    table[iu[0] + 1, iu[1] + 1] = flags[: len(iu[0])]
    table |= table.T
    ct, ca = contact_bits(table)
    tested = ((ct[:, None] & ca[None, :]) | (ct[None, :] & ca[:, None])) != 0
    assert np.array_equal(tested, table)


def test_role_tables():
    for s in ContactState:
        t = role_table(s)
        assert np.array_equal(t, t.T) and not t[0].any()
    assert role_table(FREE)[PAD, OBJECT] and not role_table(HOLDING)[PAD, OBJECT]
    assert not role_table(FREE)[OBJECT, CLUTTER] and role_table(HOLDING)[OBJECT, CLUTTER]


# ---------------------------------------------------------------------------------------------
# Agreement: the planner's checker and the plan checker judge the same configurations alike


def _configs(n: int, seed: int) -> np.ndarray:
    """Random in-limit configurations, half of them bent down towards the table."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.JOINT_LOWER, robot.JOINT_UPPER, size=(n, 7))
    near = robot.HOME_Q + rng.normal(0.0, 0.5, size=(n, 7))
    q[: n // 2] = np.clip(near[: n // 2], robot.JOINT_LOWER, robot.JOINT_UPPER)
    return q


def test_checker_and_plan_checker_agree(scene):
    checker = CollisionChecker(scene)
    replay = PlanChecker(scene.problem, scene=scene)
    rest = scene.problem.start_pose
    qs = _configs(300, 0)
    # free: the object rests at its start pose, fingers fully open
    a = checker.is_valid_batch(qs, exact=True)
    b = np.array([not replay.violations_at(q, robot.FINGER_MAX, rest) for q in qs])
    assert np.array_equal(a, b), np.flatnonzero(a != b)
    assert 0.1 < a.mean() < 0.9
    # holding: the object between the pads, 1 cm clear of the palm, in a few random attachments
    t_tcp_obj = np.eye(4)
    t_tcp_obj[2, 3] = 0.0
    while True:
        checker.set_attached(t_tcp_obj, finger_opening=0.02)
        if checker.attach_distance > 0.01:
            break
        t_tcp_obj[2, 3] += 0.005
    a = checker.is_valid_batch(qs, exact=True)
    b = np.array([not replay.violations_at(q, 0.01, rest, t_tcp_obj) for q in qs])
    assert np.array_equal(a, b), np.flatnonzero(a != b)
    assert 0.05 < a.mean() < 0.9
    # holding with the object in the palm: nothing is valid for either
    t_tcp_obj[2, 3] = -0.04
    checker.set_attached(t_tcp_obj, finger_opening=0.02)
    assert checker.attach_distance < 0
    assert not checker.is_valid_batch(qs[:20], exact=True).any()
    rules = {v.rule for q in qs[:20] for v in replay.violations_at(q, 0.01, rest, t_tcp_obj)}
    assert "robot-object" in rules
    checker.release()


def test_held_object_rules_agree_at_a_clutter_box(scene):
    """At one configuration, move the held object onto a clutter box: both checkers object."""
    checker = CollisionChecker(scene)
    replay = PlanChecker(scene.problem, scene=scene)
    q = robot.HOME_Q
    box = next(c for c in scene.problem.clutter if c.half_size is not None)
    t_wo = np.eye(4)
    t_wo[:3, 3] = box.pose[:3]
    t_tcp_obj = invert(checker.tcp_pose(q)) @ t_wo
    checker.set_attached(t_tcp_obj, 0.0)
    assert not checker.is_valid(q, exact=True)
    rules = {v.rule for v in replay.violations_at(q, 0.0, scene.problem.start_pose, t_tcp_obj)}
    assert "object-clutter" in rules
    checker.release()


def test_one_policy_per_scene(scene):
    """The checker, the plan checker and the scene's shared policy are one object."""
    p = ContactPolicy.of(scene)
    assert ContactPolicy.of(scene) is p
    assert CollisionChecker(scene).policy is p
    assert PlanChecker(scene.problem, scene=scene).policy is p
    assert ContactPolicy.of(scene, table_tolerance=0.001) is not p
