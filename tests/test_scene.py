"""Scenes: MuJoCo and MJX compile the same scene; written MJCF reloads; point clouds."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjx_reorient.world.problem import sample_problem
from mjx_reorient.world.scene import Scene, scene_point_cloud, write_scene_xml


@pytest.fixture(scope="module")
def problem():
    return sample_problem(1)


@pytest.fixture(scope="module")
def scene(problem):
    return Scene(problem)


def test_scene_layout(scene, problem):
    m = scene.model
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object") == scene.object_body
    assert m.jnt_type[m.body_jntadr[scene.object_body]] == mujoco.mjtJoint.mjJNT_FREE
    assert np.allclose(scene.object_pose(), problem.start_pose, atol=1e-9)
    assert np.allclose(scene.data.qpos[scene.arm_qpos], problem.robot_q)
    # Table top at the problem's height.
    top = m.geom_pos[scene.table_geom][2] + m.geom_size[scene.table_geom][2]
    assert top == pytest.approx(problem.table.height)
    assert len(scene.clutter_geoms) >= len(problem.clutter)
    # Robot base at the world origin.
    link0 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "link0")
    assert np.allclose(scene.data.xpos[link0], 0.0)


def test_start_state_has_no_penetration(scene):
    d = scene.data
    for i in range(d.ncon):
        assert d.contact[i].dist > -1e-3, (
            i,
            d.contact[i].geom1,
            d.contact[i].geom2,
            d.contact[i].dist,
        )


def test_object_rests_under_physics(problem):
    s = Scene(problem)
    d = s.data
    d.ctrl[:7] = problem.robot_q
    d.ctrl[7:] = 0.04
    for _ in range(250):
        mujoco.mj_step(s.model, d)
    assert np.linalg.norm(s.object_pose()[:3] - problem.start_pose[:3]) < 5e-3


def test_reproducible(problem):
    a = Scene(sample_problem(1)).spec.to_xml()
    b = Scene(sample_problem(1)).spec.to_xml()
    assert a == b


def test_write_scene_xml_reloads(tmp_path, problem, scene):
    path = write_scene_xml(problem, tmp_path / "scene.xml")
    assert any((tmp_path / "scene_assets").glob("*.obj"))
    m = mujoco.MjModel.from_xml_path(str(path))
    assert m.nbody == scene.model.nbody and m.ngeom == scene.model.ngeom
    assert m.nq == scene.model.nq


def test_mjx_put_model_and_forward(scene):
    import jax
    from mujoco import mjx

    mm = scene.mjx_model
    d = mjx.put_data(scene.model, scene.data)
    # Kinematics only: a jitted mjx.forward of the whole scene (every mesh pair's collision)
    # takes minutes to compile on a loaded 2-core CPU; the collision kernels have their own tests.
    d = jax.jit(mjx.kinematics)(mm, d)
    assert np.allclose(np.asarray(d.xpos), scene.data.xpos, atol=1e-4)


def test_point_cloud(problem):
    pc = scene_point_cloud(
        problem.obj, problem.start_pose, problem.table, n_object=512, n_table=256, seed=0
    )
    assert pc.shape == (768, 3) and pc.dtype == np.float32
    assert np.all(np.isfinite(pc))
    assert np.allclose(pc[512:, 2], problem.table.height)
    assert pc[:512, 2].min() > problem.table.height - 2e-3
    assert np.array_equal(
        pc, scene_point_cloud(problem.obj, problem.start_pose, problem.table, 512, 256, seed=0)
    )
