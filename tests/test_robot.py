"""Tests of the Panda model: DH kinematics, limits, contacts, MJX, actuation and a real grasp."""

from __future__ import annotations

import os

# MJX compiles about 100 times faster on a CPU without XLA's fusion emitters (see LEADS.md);
# this only takes effect if nothing imported jax before this module.
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")

import mujoco
import numpy as np
import pytest

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import matrix_to_quat, rotation_angle
from mjx_reorient.world import robot


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return robot.load_model()


def _random_q(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(robot.JOINT_LOWER, robot.JOINT_UPPER, size=(n, 7))


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def test_tcp_matches_dh_table(model):
    data = mujoco.MjData(model)
    arm = robot.arm_qpos_ids(model)
    site = model.site(robot.TCP_SITE).id
    flange = model.site(robot.FLANGE_SITE).id
    qs = _random_q(50, seed=0)
    want = robot.dh_forward_kinematics(qs)
    want_flange = robot.dh_forward_kinematics(qs, frame="flange")
    assert want.shape == (50, 4, 4)
    for q, t, tf in zip(qs, want, want_flange, strict=True):
        data.qpos[arm] = q
        mujoco.mj_kinematics(model, data)
        assert np.linalg.norm(data.site_xpos[site] - t[:3, 3]) < 1e-6
        assert rotation_angle(data.site_xmat[site].reshape(3, 3), t[:3, :3]) < 1e-6
        assert np.linalg.norm(data.site_xpos[flange] - tf[:3, 3]) < 1e-6
    # Franka's documented "ready" pose puts the tcp at about (0.307, 0, 0.487), pointing down.
    home = robot.dh_forward_kinematics(robot.HOME_Q)
    np.testing.assert_allclose(home[:3, 3], [0.307, 0.0, 0.487], atol=2e-3)
    np.testing.assert_allclose(home[:3, 2], [0.0, 0.0, -1.0], atol=1e-3)


def test_dh_rejects_bad_shape():
    with pytest.raises(InvalidConfig):
        robot.dh_forward_kinematics(np.zeros(6))
    with pytest.raises(InvalidConfig, match="valid frames"):
        robot.dh_forward_kinematics(np.zeros(7), frame="elbow")


def test_joint_ranges_are_published_limits(model):
    ids = [model.joint(n).id for n in robot.ARM_JOINTS]
    assert all(model.jnt_limited[ids])
    np.testing.assert_array_equal(model.jnt_range[ids, 0], robot.JOINT_LOWER)
    np.testing.assert_array_equal(model.jnt_range[ids, 1], robot.JOINT_UPPER)
    fingers = [model.joint(n).id for n in robot.FINGER_JOINTS]
    np.testing.assert_array_equal(model.jnt_range[fingers], [[0, robot.FINGER_MAX]] * 2)
    act = [model.actuator(n).id for n in robot.ARM_ACTUATORS]
    np.testing.assert_array_equal(model.actuator_ctrlrange[act], model.jnt_range[ids])
    key = model.key("home")
    np.testing.assert_array_equal(key.qpos[robot.arm_qpos_ids(model)], robot.HOME_Q)


def test_name_lookups(model):
    np.testing.assert_array_equal(robot.arm_qpos_ids(model), np.arange(7))
    np.testing.assert_array_equal(robot.finger_qpos_ids(model), [7, 8])
    geoms = robot.robot_collision_geoms(model)
    names = [model.geom(g).name for g in geoms]
    assert all("_col" in n for n in names)
    assert {"hand_col0", "left_finger_col0", "right_finger_col0", "link0_col0"} <= set(names)
    assert all(model.geom_type[g] != mujoco.mjtGeom.mjGEOM_CYLINDER for g in geoms)
    spec = robot.load_spec()
    spec.worldbody.add_body(name="table").add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.5, 0.5, 0.02], group=3
    )
    scene = spec.compile()
    assert len(robot.robot_collision_geoms(scene)) == len(geoms)
    empty = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
    with pytest.raises(InvalidConfig, match="valid joints"):
        robot.arm_qpos_ids(empty)
    with pytest.raises(InvalidConfig):
        robot.robot_collision_geoms(empty)


def test_home_has_no_contacts(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    assert data.ncon == 0
    for w in (0.0, robot.FINGER_MAX):  # closed and open fingers alike
        data.qpos[robot.finger_qpos_ids(model)] = w
        mujoco.mj_forward(model, data)
        assert data.ncon == 0


def test_self_collision_fraction_is_plausible(model):
    data = mujoco.MjData(model)
    arm = robot.arm_qpos_ids(model)
    qs = _random_q(2000, seed=1)
    hits = 0
    for q in qs:
        data.qpos[arm] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        hits += data.ncon > 0
    assert 0.02 < hits / len(qs) < 0.4


def test_mjx_kinematics_matches_mujoco(model):
    import jax
    from mujoco import mjx

    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mx = mjx.put_model(model)
    out = jax.jit(mjx.kinematics)(mx, mjx.put_data(model, data))
    want = robot.dh_forward_kinematics(robot.HOME_Q)[:3, 3]
    np.testing.assert_allclose(np.asarray(out.site_xpos)[model.site("tcp").id], want, atol=1e-5)


@pytest.mark.slow
def test_mjx_forward_runs(model):
    import jax
    from mujoco import mjx

    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    out = jax.jit(mjx.forward)(mjx.put_model(model), mjx.put_data(model, data))
    assert np.all(np.isfinite(np.asarray(out.qacc)))
    # Home is collision-free: every candidate contact MJX reports has positive distance.
    assert np.all(np.asarray(out._impl.contact.dist) > 0)


def test_arm_holds_home_and_tracks_a_trajectory(model):
    data = mujoco.MjData(model)
    arm = robot.arm_qpos_ids(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    while data.time < 2.0:
        mujoco.mj_step(model, data)
    assert np.max(np.abs(data.qpos[arm] - robot.HOME_Q)) < 0.02

    # A 2 s minimum-jerk move, peak joint speed 0.47 rad/s: the position servos lag by about
    # kv / kp * speed, i.e. under 1e-2 rad.
    goal = robot.HOME_Q + np.array([0.5, 0.4, -0.5, 0.5, 0.5, -0.5, 0.5])
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    worst = 0.0
    while data.time < 2.5:
        data.ctrl[:7] = robot.HOME_Q + _min_jerk(data.time / 2.0) * (goal - robot.HOME_Q)
        mujoco.mj_step(model, data)
        worst = max(worst, float(np.max(np.abs(data.qpos[arm] - data.ctrl[:7]))))
    assert worst < 1e-2
    assert np.max(np.abs(data.qpos[arm] - goal)) < 1e-3


def test_fingers_move_together(model):
    data = mujoco.MjData(model)
    fingers = robot.finger_qpos_ids(model)
    grip = model.actuator(robot.FINGER_ACTUATOR).id
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    for target in (0.0, robot.FINGER_MAX, 0.02):
        data.ctrl[grip] = target
        for _ in range(500):
            mujoco.mj_step(model, data)
        np.testing.assert_allclose(data.qpos[fingers], [target, target], atol=1e-3)


def test_grasp_holds_half_kilogram_box():
    spec = robot.load_spec()
    # The box floats (gravcomp) while the fingers close, then gets its weight back.
    body = spec.worldbody.add_body(name="box", gravcomp=1)
    body.add_freejoint()
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.025] * 3, mass=0.5, friction=[1.0, 0.02, 1e-4]
    )
    model = spec.compile()
    data = mujoco.MjData(model)
    box = model.body("box").id
    tcp = model.site(robot.TCP_SITE).id
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_kinematics(model, data)
    adr = model.jnt_qposadr[model.body_jntadr[box]]
    data.qpos[adr : adr + 3] = data.site_xpos[tcp]
    data.qpos[adr + 3 : adr + 7] = matrix_to_quat(data.site_xmat[tcp].reshape(3, 3))
    data.ctrl[:] = model.key("home").ctrl
    data.ctrl[model.actuator(robot.FINGER_ACTUATOR).id] = 0.0

    move = np.array([0.8, 0.3, 0.0, 0.5, 0.0, -0.8, 0.0])
    for k in range(1500):
        if k == 300:
            model.body_gravcomp[box] = 0.0
        if k >= 500:
            data.ctrl[:7] = robot.HOME_Q + _min_jerk((k - 500) / 500) * move
        mujoco.mj_step(model, data)
    gap = data.qpos[robot.finger_qpos_ids(model)].sum()
    assert abs(gap - 0.05) < 2e-3
    assert np.linalg.norm(data.xpos[box] - data.site_xpos[tcp]) < 5e-3
