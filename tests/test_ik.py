"""Tests of mjx_reorient.motion.ik: reachable targets are solved, unreachable ones fail, limits hold."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjx_reorient.errors import InvalidConfig, InvalidPose
from mjx_reorient.geometry import rotation_angle
from mjx_reorient.motion import ik
from mjx_reorient.world import robot


@pytest.fixture(scope="module")
def model():
    return robot.load_model()


def _random_targets(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.JOINT_LOWER, robot.JOINT_UPPER, size=(n, 7))
    return q, robot.dh_forward_kinematics(q)


def _mj_tcp(model, q):
    d = mujoco.MjData(model)
    d.qpos[robot.arm_qpos_ids(model)] = q
    mujoco.mj_kinematics(model, d)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)
    return d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3).copy()


@pytest.mark.parametrize("solver", ["dls", "mink"])
def test_reachable_targets_solved(model, solver):
    n = 60 if solver == "dls" else 25
    _, targets = _random_targets(n, seed=3)
    cfg = ik.IKConfig(solver=solver, n_seeds=8)
    results = ik.solve_ik_batch(model, targets, robot.HOME_Q, cfg)
    assert len(results) == n
    assert np.mean([r.success for r in results]) >= 0.95
    for r, t in zip(results, targets, strict=True):
        if not r.success:
            assert r.q is None
            continue
        assert r.q.shape == (7,)
        assert np.all(r.q >= robot.JOINT_LOWER) and np.all(r.q <= robot.JOINT_UPPER)
        # Independent check with a fresh MjData (not the solver's).
        pos, rot = _mj_tcp(model, r.q)
        assert np.linalg.norm(pos - t[:3, 3]) <= cfg.pos_tol
        assert rotation_angle(rot, t[:3, :3]) <= cfg.rot_tol
        assert r.pos_err <= cfg.pos_tol and r.rot_err <= cfg.rot_tol
        assert 1 <= r.seeds_tried <= cfg.n_seeds + 1


def test_q_init_at_solution_converges_immediately(model):
    q, targets = _random_targets(1, seed=5)
    r = ik.solve_ik(model, targets[0], q[0], ik.IKConfig(solver="mink"))
    assert r.success and r.seeds_tried == 1 and r.iterations == 0
    assert np.allclose(r.q, q[0])


@pytest.mark.parametrize("solver", ["dls", "mink"])
def test_unreachable_target_fails(model, solver):
    target = np.eye(4)
    target[:3, 3] = [2.0, 0.0, 0.5]
    r = ik.solve_ik(model, target, config=ik.IKConfig(solver=solver, n_seeds=2))
    assert not r.success and r.q is None
    assert r.pos_err > 1.0
    assert r.seeds_tried == 3


def test_validity_fn_rejects_and_next_seed_is_tried(model):
    _, targets = _random_targets(1, seed=11)
    calls = []

    def reject_first(q):
        calls.append(q)
        return len(calls) > 1

    r = ik.solve_ik(model, targets[0], config=ik.IKConfig(n_seeds=8), validity_fn=reject_first)
    assert len(calls) >= 1
    if r.success:
        assert len(calls) >= 2 and r.seeds_tried >= 2
        assert np.allclose(r.q, calls[-1])
    never = ik.solve_ik(
        model, targets[0], config=ik.IKConfig(n_seeds=3), validity_fn=lambda q: False
    )
    assert not never.success and never.seeds_tried == 4


def test_batch_equals_single_and_deterministic(model):
    _, targets = _random_targets(6, seed=8)
    cfg = ik.IKConfig(n_seeds=4, solver="dls")
    batch = ik.solve_ik_batch(model, targets, robot.HOME_Q, cfg)
    again = ik.solve_ik_batch(model, targets, robot.HOME_Q, cfg)
    for i, (a, b) in enumerate(zip(batch, again, strict=True)):
        single = ik.solve_ik(model, targets[i], robot.HOME_Q, cfg)
        for other in (b, single):
            assert a.success == other.success and a.seeds_tried == other.seeds_tried
            if a.success:
                assert np.allclose(a.q, other.q, atol=1e-9)


def test_scene_uses_robot_at_origin(model):
    from mjx_reorient.world.problem import sample_problem
    from mjx_reorient.world.scene import Scene

    scene = Scene(sample_problem(0))
    q, targets = _random_targets(1, seed=21)
    r = ik.solve_ik(scene, targets[0])
    assert r.success
    scene.data.qpos[scene.arm_qpos] = r.q
    mujoco.mj_kinematics(scene.model, scene.data)
    sid = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)
    assert np.linalg.norm(scene.data.site_xpos[sid] - targets[0][:3, 3]) <= 1e-3


def test_bad_input_raises(model):
    with pytest.raises(InvalidPose):
        ik.solve_ik(model, np.full((4, 4), np.nan))
    with pytest.raises(InvalidPose):
        ik.solve_ik(model, np.ones((4, 4)))
    with pytest.raises(InvalidPose):
        ik.solve_ik(model, np.eye(3))
    with pytest.raises(InvalidConfig):
        ik.solve_ik(model, np.eye(4), q_init=np.zeros(6))
    with pytest.raises(InvalidConfig):
        ik.IKConfig(solver="newton")
    with pytest.raises(InvalidConfig):
        ik.IKConfig(pos_tol=-1.0)
    with pytest.raises(InvalidConfig):
        ik.solve_ik("not a model", np.eye(4))
