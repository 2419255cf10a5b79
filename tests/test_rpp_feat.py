"""The fast RPP (features, numpy forward, training on reward tables) and eval-rpp's metrics."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mjx_reorient.errors import InvalidModel
from mjx_reorient.learn.rpp_feat import FEATURES, FeatRPP, candidate_features
from mjx_reorient.learn.rpp_feat_train import FeatTrainConfig, _forward_np, greedy_scores, train
from mjx_reorient.learn.rpp_pool import reward_table
from mjx_reorient.search.rpp_eval import baseline_orders, oracle_order, order_metrics


def _ref(direct, costs, grasp=True):
    k = len(costs) + 1
    return {
        "n_candidates": k,
        "grasp_at_start": grasp,
        "grasp_at_goal": True,
        "direct_feasible": direct,
        "cand_cost": [] if direct else costs,
    }


def test_order_metrics_count_what_they_say():
    refs = [
        _ref(True, [None, None, None]),
        _ref(False, [None, 300.0, 250.0]),
        _ref(False, [None, None, None]),  # needs two reorientations: not scored on candidates
        _ref(False, [100.0, None, None], grasp=False),  # no grasp at start: skipped
    ]
    goal = 3
    orders = [
        np.array([goal, 0, 1, 2]),
        np.array([1, 2, 0, goal]),
        np.array([0, 1, 2, goal]),
        np.array([0, 1, 2, goal]),
    ]
    m = order_metrics(orders, refs)
    assert m["n"] == 3 and m["n_reorient"] == 1
    assert m["direct_right"] == pytest.approx(100.0)
    assert m["first_feasible"] == 100.0 and m["best_in_top3"] == 100.0
    bad = order_metrics([np.array([0, 1, 2, goal]), np.array([goal, 0, 1, 2])] + orders[2:], refs)
    assert bad["direct_right"] == pytest.approx(100.0 / 3)
    assert bad["first_feasible"] == 0.0 and bad["first_cand_feasible"] == 0.0
    # the oracle is right on everything it is scored on
    o = order_metrics([oracle_order(r) for r in refs], refs)
    assert o["direct_right"] == 100.0 and o["first_feasible"] == 100.0
    b = baseline_orders(4, np.random.default_rng(0))
    assert b["goal-first"][0] == goal and b["placement"][-1] == goal
    assert sorted(b["random"]) == [0, 1, 2, 3]


def test_reward_table_takes_each_candidates_cheapest_feasible_pair():
    entry = {
        "n_cand": 3,
        "pair_cand": np.array([0, 0, 1, 2]),
        "pair_segs": np.array([[0, 1, 2, 3], [0, 4, 2, 3], [5, 1, 2, 3], [0, 1, -1, -1]]),
    }
    seg = np.array([5.0, 5.0, 5.0, 5.0, 3.0, 19.0])  # row 5 predicted to fail
    r = reward_table(entry, seg, 15.0)
    assert r[0] == pytest.approx(5 + 2 - 10 * 18 / 100)  # the cheaper of its two pairs
    assert r[1] == pytest.approx(5 - 800 / 100)  # its only pair fails
    assert r[2] == pytest.approx(5 + 2 - 10 * 10 / 100)


@pytest.mark.slow  # the object's grasps and a grasp table (10-60 s on a loaded CPU)
def test_features_and_forward():
    from mjx_reorient.motion.grasp_table import GraspTable
    from mjx_reorient.motion.sequence import Sequencer
    from mjx_reorient.world.problem import sample_problem

    p = sample_problem(8)
    gs = GraspTable(Sequencer(p), 0.07).grasps
    c = p.candidate_poses(5, 6, 0)
    f = candidate_features(p, c, gs)
    assert f.shape == (len(c), len(FEATURES)) and np.isfinite(f).all()
    assert f[-1, FEATURES.index("is_goal")] == 1 and f[:-1, FEATURES.index("is_goal")].sum() == 0
    # the goal row counts the direct sequence's grasps on both sides
    assert f[-1, 0] == f[-1, 1] == f[-1, FEATURES.index("log_n_direct")]
    rng = np.random.default_rng(0)
    w = {
        "x_mean": np.zeros(len(FEATURES)),
        "x_std": np.ones(len(FEATURES)),
        "Dense_0/kernel": rng.normal(size=(len(FEATURES), 4)),
        "Dense_0/bias": np.zeros(4),
        "Dense_1/kernel": rng.normal(size=(4, 1)),
        "Dense_1/bias": np.zeros(1),
    }
    net = {"kind": "rpp_feat", "features": list(FEATURES), "hidden": [4]}
    rpp = FeatRPP(net, w)
    q = rpp.q(p, c, grasps=gs)
    assert q.shape == (len(c),)
    assert np.allclose(q, _forward_np(w, f), atol=1e-4)
    with pytest.raises(InvalidModel):
        FeatRPP({**net, "features": ["x"]}, w)
    with pytest.raises(InvalidModel):
        FeatRPP(net, {k: v for k, v in w.items() if k != "Dense_1/bias"})


@pytest.mark.slow  # JAX compile and 3,000 updates
def test_training_learns_a_reward_that_follows_a_feature():
    """Rewards that are high exactly where feature 2 is large: the trained MLP's greedy choice
    must pick the best candidate on held-out problems (a random MLP does not)."""
    rng = np.random.default_rng(1)
    e, k, nf = 120, 31, len(FEATURES)
    X = rng.normal(size=(e, k, nf)).astype(np.float32)
    R = np.where(X[..., 2] > 0.8, 4.0 + X[..., 2], -3.0).astype(np.float32)
    V = np.ones((e, k), bool)
    cfg = FeatTrainConfig(steps=3000, eval_every=1000, lr=1e-3, hidden=(16,))
    params, info = train(X, R, V, np.arange(e), cfg, log=None)
    q = _forward_np(params, X)
    assert greedy_scores(q, R, V)["best"] >= 0.8
    assert json.dumps(info["history"])  # JSON-able, for model.json


def test_gate_rejects_an_rpp_that_loses_to_a_heuristic(tmp_path):
    from mjx_reorient.learn.rpp_gate import apply, decide

    def fig(a, b, c, d):
        return {"direct_right": a, "first_feasible": b, "first_cand_feasible": c, "best_in_top3": d}

    metrics = {
        "goal-first": fig(75, 0, 15, 5),
        "grasp count": fig(90, 55, 80, 25),
        "random": fig(30, 40, 40, 15),
    }
    good = {**metrics, "rpp": fig(92, 60, 80, 30)}
    bad = {**metrics, "rpp": fig(95, 90, 79, 90)}  # one figure below the grasp-count order
    assert decide(good)["ship"] and not decide(bad)["ship"]
    assert not decide({**metrics, "rpp": fig(90, 55, 80, 25)})["ship"]  # a tie is no win
    (tmp_path / "model.json").write_text(json.dumps({"networks": {"pce": {}, "rpp": {"k": 1}}}))
    g = apply(tmp_path, bad, {"n_problems": 3})
    meta = json.loads((tmp_path / "model.json").read_text())
    assert "rpp" not in meta["networks"] and g["rejected_network"] == {"k": 1}
    assert meta["provenance"]["rpp_gate"]["ship"] is False
