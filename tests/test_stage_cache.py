"""The on-disk stage cache: a second planner loads every stage, lowers none, and plans the same."""

from __future__ import annotations

import numpy as np
import pytest

from mjx_reorient.batch import planner_stages, stage_cache
from mjx_reorient.batch.backends import kernel_check_fn
from mjx_reorient.batch.batched_planner import BatchedPlanner
from mjx_reorient.batch.planner_config import BatchedPlannerConfig
from mjx_reorient.world.robot import HOME_Q

CFG = BatchedPlannerConfig(batch_size=4, max_iters=150, check_block=4096, shortcut_rounds=10)


def _wall(_p, q, finger, attach):
    """A wall in joint 1 with a gap where joint 2 > 0.3."""
    return (q[0] > -0.2) & (q[0] < 0.2) & (q[1] < 0.3), 0.0


def _queries():
    qs = np.tile(HOME_Q, (6, 1))
    qg = qs.copy()
    qs[:, 0], qg[:, 0] = -1.0, 1.0
    qs[:, 1] = qg[:, 1] = np.linspace(-1.0, 0.5, 6)
    return qs, qg


def _fields(r):
    return [np.asarray(getattr(r, k)) for k in ("success", "status", "iterations", "paths")]


@pytest.mark.gpu
def test_a_second_planner_loads_the_stages_without_lowering(monkeypatch, tmp_path):
    monkeypatch.setenv("MJX_REORIENT_JAX_CACHE", str(tmp_path))
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    monkeypatch.delenv(stage_cache.ENV, raising=False)
    check = kernel_check_fn(_wall, np.float32(0), chunk=64)._replace(key="test-wall")
    qs, qg = _queries()
    first = BatchedPlanner(check, CFG).plan(qs, qg, seed=3)
    stored = sorted((tmp_path / "stages").iterdir())
    assert len(stored) >= 4 and first.success.any()

    def no_lowering(self, name):
        raise AssertionError(f"stage {name} was traced again")

    monkeypatch.setattr(planner_stages.PlannerStages, "_fn", no_lowering)
    second = BatchedPlanner(check, CFG).plan(qs, qg, seed=3)
    for a, b in zip(_fields(first), _fields(second), strict=True):
        np.testing.assert_array_equal(a, b)

    # A damaged entry is compiled again, not used; another checker key is another entry.
    monkeypatch.undo()
    monkeypatch.setenv("MJX_REORIENT_JAX_CACHE", str(tmp_path))
    for p in stored:
        p.write_bytes(b"not a program")
    third = BatchedPlanner(check, CFG).plan(qs, qg, seed=3)
    for a, b in zip(_fields(first), _fields(third), strict=True):
        np.testing.assert_array_equal(a, b)
    BatchedPlanner(check._replace(key="other"), CFG).plan(qs, qg, seed=3)
    assert len(list((tmp_path / "stages").iterdir())) == 2 * len(stored)


@pytest.mark.parametrize("value", ["off", "0", ""])
def test_the_cache_switches_off(monkeypatch, tmp_path, value):
    monkeypatch.setenv("MJX_REORIENT_JAX_CACHE", str(tmp_path))
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    assert stage_cache.folder() == tmp_path / "stages"
    monkeypatch.setenv(stage_cache.ENV, value)
    assert stage_cache.folder() is None
    monkeypatch.setenv("MJX_REORIENT_JAX_CACHE", "off")
    monkeypatch.delenv(stage_cache.ENV)
    assert stage_cache.folder() is None


def test_the_kernels_tree_gives_one_key_in_every_build():
    """mjx.Model's static arrays print with their address; the key must not (a miss per process)."""
    import jax

    from mjx_reorient.batch import kernel_build as kb
    from mjx_reorient.world.problem import sample_problem
    from mjx_reorient.world.scene import Scene

    scene = Scene(sample_problem(1))
    a, b = (jax.tree_util.tree_structure(kb.make_sphere_kernel(scene, padding=0.0)) for _ in "ab")
    assert str(a) != str(b)  # the addresses: why str(treedef) cannot be the key
    assert stage_cache.treedef_text(a) == stage_cache.treedef_text(b)
    assert "0x" not in stage_cache.treedef_text(a)
    other = jax.tree_util.tree_structure(kb.make_sphere_kernel(scene, padding=0.0, kinematics="mjx"))
    assert stage_cache.treedef_text(other) != stage_cache.treedef_text(a)
    assert stage_cache.treedef_text(jax.tree_util.tree_structure({"x": 1, "y": (2, 3)})) != (
        stage_cache.treedef_text(jax.tree_util.tree_structure({"x": 1, "z": (2, 3)}))
    )


def test_no_stage_is_stored_on_a_cpu(monkeypatch, tmp_path):
    """XLA:CPU executables from JAX's persistent cache serialise without their kernels: off there."""
    import jax

    monkeypatch.setenv("MJX_REORIENT_JAX_CACHE", str(tmp_path))
    monkeypatch.delenv(stage_cache.ENV, raising=False)
    assert stage_cache.supported() == (jax.devices()[0].platform != "cpu")
    if jax.devices()[0].platform != "cpu":
        pytest.skip("a GPU: the stage cache is on")
    check = kernel_check_fn(_wall, np.float32(0), chunk=64)._replace(key="test-wall")
    qs, qg = _queries()
    assert BatchedPlanner(check, CFG).plan(qs, qg, seed=3).success.any()
    assert not (tmp_path / "stages").exists()
