"""The RPP Q-network: jit, shapes, no NaN, traces, numpy == Flax, clouds deterministic."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_reorient.errors import InvalidModel
from mjx_reorient.learn import rpp, rpp_numpy
from mjx_reorient.learn.config import RPPConfig
from mjx_reorient.learn.export import flatten
from mjx_reorient.learn.features import (
    cloud_config,
    fps_order,
    group_indices,
    problem_clouds,
)

CFG = RPPConfig(
    n_points=64,
    k_neighbors=4,
    n_groups=(24, 12),
    embed_dim=16,
    heads=2,
    n_attention=4,
    fuse_dim=32,
    mlp_hidden=16,
)


@pytest.fixture(scope="module")
def problem():
    from mjx_reorient.learn.episodes import pool_problem

    return pool_problem(3)


@pytest.fixture(scope="module")
def candidates(problem):

    p = problem
    return p.candidate_poses(2, 3, 0)


def _inputs(problem, candidates, cfg=CFG):
    pc = problem_clouds(problem, candidates, cloud_config(rpp.network_config(cfg)), seed=0)
    clouds = np.concatenate([pc.init[None], pc.candidates])
    return clouds, group_indices(clouds, cfg.n_groups, cfg.k_neighbors)


def test_clouds_deterministic_and_in_base_frame(problem, candidates):
    a, ga = _inputs(problem, candidates)
    b, gb = _inputs(problem, candidates)
    np.testing.assert_array_equal(a, b)
    assert all(np.array_equal(x, y) for x, y in zip(ga, gb, strict=True))
    assert a.shape == (len(candidates) + 1, CFG.n_points, 4)
    obj = a[1:, :, 3] == 1.0
    assert np.all(obj.sum(1) == CFG.n_points // 2)
    # the object's points of each candidate sit around that candidate's position
    centre = np.array([a[k + 1][obj[k], :2].mean(0) for k in range(len(candidates))])
    assert np.all(np.linalg.norm(centre - candidates[:, :2], axis=1) < 0.1)


def test_fps_prefix_spreads_points():
    rng = np.random.default_rng(0)
    pts = rng.uniform(size=(1, 200, 3))
    pts[0, :100] *= 0.01  # a dense clump at the origin
    out = fps_order(pts, 20)
    assert sorted(map(tuple, out[0])) == sorted(map(tuple, pts[0]))
    # FPS takes at most a couple of points from the clump of half the cloud
    assert np.sum(np.linalg.norm(out[0, :20], axis=1) < 0.02) <= 2


def test_network_jits_shape_no_nan_and_traces_once(problem, candidates):
    clouds, groups = _inputs(problem, candidates)
    params = rpp.init_params(CFG, jax.random.key(0))
    n = {"q": 0}

    def f(p, c, g):
        n["q"] += 1
        return rpp.q_values(CFG, p, c, g)

    fj = jax.jit(f)
    q = fj(params, clouds, groups)
    assert q.shape == (len(candidates),)
    assert np.all(np.isfinite(np.asarray(q)))
    fj(params, clouds + 0.01, groups)
    fj(jax.tree.map(lambda x: x * 1.1, params), clouds, groups)
    assert n["q"] == 1


def test_start_and_goal_encoded_once_per_problem(problem, candidates, monkeypatch):
    """q_values runs the Neighbor Embedding once over 1 + K clouds, not per candidate."""
    clouds, groups = _inputs(problem, candidates)
    params = rpp.init_params(CFG, jax.random.key(0))
    calls = []
    orig = rpp.RPPNet.encode

    def counting(self, c, g):
        calls.append(c.shape[0])
        return orig(self, c, g)

    monkeypatch.setattr(rpp.RPPNet, "encode", counting)
    rpp.q_values(CFG, params, clouds, groups)
    assert calls == [len(candidates) + 1]


def test_numpy_forward_equals_flax(problem, candidates):
    params = rpp.init_params(CFG, jax.random.key(3))
    net = rpp.network_config(CFG)
    weights = {k[4:]: v for k, v in flatten({"params": params}, "rpp").items()}
    fwd = rpp_numpy.load(net, weights)
    clouds, groups = _inputs(problem, candidates)
    q_flax = np.asarray(jax.jit(lambda p, c, g: rpp.q_values(CFG, p, c, g))(params, clouds, groups))
    np.testing.assert_allclose(fwd.q_clouds(clouds, groups), q_flax, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(fwd.q(problem, candidates), q_flax, rtol=1e-4, atol=1e-5)
    # the batched (pairs) forward agrees with the per-problem one
    k = len(candidates)
    idx = np.array([[0, 0], [1, k], [k, k]])
    c3 = jnp.asarray(clouds[idx])
    g3 = tuple(jnp.asarray(g[idx]) for g in groups)
    np.testing.assert_allclose(
        np.asarray(rpp.q_batch(CFG, params, c3, g3)), q_flax[[0, k - 1]], rtol=1e-4, atol=1e-5
    )


def test_numpy_forward_rejects_mismatched_weights():
    params = rpp.init_params(CFG, jax.random.key(0))
    weights = {k[4:]: v for k, v in flatten({"params": params}, "rpp").items()}
    net = dict(rpp.network_config(CFG), embed_dim=32)
    with pytest.raises(InvalidModel):
        rpp_numpy.load(net, weights)
    del weights[next(k for k in weights if k.endswith("att1/qk/kernel"))]
    with pytest.raises(InvalidModel):
        rpp_numpy.load(rpp.network_config(CFG), weights)
