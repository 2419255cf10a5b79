"""The scene-aware PCE: its features, its two heads, the export, and the gate against baselines."""

from __future__ import annotations

import numpy as np
import pytest

from mjx_reorient.batch import segment_features as sf
from mjx_reorient.batch.encoding import encode
from mjx_reorient.batch.label_features import LabelFeatures
from mjx_reorient.learn.config import ScenePCEConfig
from mjx_reorient.world import robot


def _scene(boxes=()):
    lo = np.array([b[0] for b in boxes], float).reshape(-1, 3)
    hi = np.array([b[1] for b in boxes], float).reshape(-1, 3)
    return sf.SceneGeometry(0.0, lo, hi, np.array([-0.02, -0.02, 0.0]), np.array([0.02, 0.02, 0.1]))


def _down_tcp(x, y, z):
    t = np.eye(4)
    t[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach (tcp z) pointing down
    t[:3, 3] = (x, y, z)
    return t


def _segments(goal, n=1, carrying=False):
    home = robot.dh_forward_kinematics(robot.HOME_Q, "tcp")
    obj = np.eye(4)
    obj[:3, 3] = goal[:3, 3] - [0, 0, 0.05]
    return sf.Segments(
        start_tcp=np.tile(home, (n, 1, 1)),
        goal_tcp=np.tile(goal, (n, 1, 1)),
        carrying=np.full(n, carrying),
        retreat_first=np.zeros(n, bool),
        final_retreat=np.zeros(n, bool),
        obj_start=np.tile(obj, (n, 1, 1)),
        width=np.full(n, 0.04),
    )


def test_features_see_clutter_on_the_approach_and_start_with_the_pose_encoding():
    goal = _down_tcp(0.5, 0.0, 0.1)
    names = sf.feature_names()
    free = sf.segment_features(_scene(), _segments(goal))
    assert free.shape == (1, len(names)) and np.all(np.isfinite(free))
    seg = _segments(goal)
    np.testing.assert_allclose(
        free[:, :16],
        encode(seg.start_tcp, seg.goal_tcp, seg.carrying, np.tile([0.04, 0.04, 0.1], (1, 1))),
    )
    i = names.index("last_hand_clutter")
    assert free[0, i] == pytest.approx(sf.FAR)  # no clutter at all
    # A box just above the grasp, on the straight approach from 8 cm above: clearance < 0.
    blocked = sf.segment_features(_scene([([0.47, -0.03, 0.15], [0.53, 0.03, 0.17])]), seg)
    assert blocked[0, i] < 0.0
    # Far away: the same clearance as without clutter (clipped).
    far = sf.segment_features(_scene([([-0.6, -0.6, 0.0], [-0.5, -0.5, 0.1])]), seg)
    assert far[0, i] == pytest.approx(sf.FAR)
    # The hand low over the table: the hand-table clearance drops with the grasp height.
    low = sf.segment_features(_scene(), _segments(_down_tcp(0.5, 0.0, 0.01)))
    j = names.index("last_hand_table")
    assert low[0, j] < free[0, j]
    # Reach grows with the distance from the base.
    k = names.index("goal_reach")
    far_goal = sf.segment_features(_scene(), _segments(_down_tcp(0.8, 0.0, 0.1)))
    assert far_goal[0, k] > free[0, k]


def test_features_refuse_nan():
    seg = _segments(_down_tcp(0.5, 0.0, 0.1))
    bad = sf.Segments(**{**seg.__dict__, "goal_tcp": np.full((1, 4, 4), np.nan)})
    from mjx_reorient.errors import InvalidConfig

    with pytest.raises(InvalidConfig):
        sf.segment_features(_scene(), bad)


def synthetic(n, seed, d=12):
    """Features whose failure is a half-space of two columns and cost a smooth function."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, d)).astype(np.float32)
    ok = x[:, 0] + 0.5 * x[:, 1] < 0.9
    cost = np.where(ok, 5.0 + 2.0 * np.tanh(x[:, 2]) + 0.5 * x[:, 3] ** 2, 20.0).astype(np.float32)
    cols = sf.feature_names()
    full = np.zeros((n, len(cols)), np.float32)
    full[:, :d] = x
    full[:, cols.index("tcp_dist")] = np.abs(x[:, 5])
    return LabelFeatures(
        x=full,
        cost=cost,
        success=ok,
        scene_id=rng.integers(0, 20, n).astype(np.int32),
        object=np.array(["o"] * n),
        kind=np.zeros(n, np.int8),
        q_start=np.zeros((n, 7), np.float32),
        q_goal=np.tile(np.abs(x[:, 5:6]), (1, 7)).astype(np.float32),
        source="synthetic",
    )


@pytest.fixture(scope="module")
def trained():
    from mjx_reorient.learn.pce_scene import train_scene_pce

    tr = synthetic(3000, 0)
    cfg = ScenePCEConfig(hidden=(64, 32), epochs=40, batch=128, lr=3e-3, min_steps=800)
    return tr, train_scene_pce(cfg, tr.x, tr.cost, tr.success, tr.scene_id, seed=0)


def test_scene_pce_learns_both_heads_and_its_solver_output_is_consistent(trained):
    tr, pce = trained
    te = synthetic(1500, 1)
    fwd = pce.forward()
    p, c = fwd.parts(te.x)
    m = fwd(te.x)
    assert np.all((p >= 0) & (p <= 1)) and np.all(np.isfinite(c))
    thr = pce.network["feasible_threshold"]
    np.testing.assert_array_equal(m < thr, p >= pce.network["p_threshold"])
    assert ((m < thr) == te.success).mean() > 0.9
    ok = te.success
    assert (
        np.abs(c[ok] - te.cost[ok]).mean()
        < 0.6 * np.abs(np.median(tr.cost[tr.success]) - te.cost[ok]).mean()
    )


def _reference_parts(net, w, x):
    """Standardise, clip to +-zclip, the plain MLPs (two, or a shared trunk and two outputs) in
    float64, calibrated sigmoid and destandardised cost."""
    mu, sd = w["pce/norm/x_mean"].astype(np.float64), w["pce/norm/x_std"].astype(np.float64)
    h0 = np.clip((x - mu) / sd, -net["zclip"], net["zclip"])
    n_hidden = len(net["hidden"])
    out = {}
    for head in ("feas", "cost"):
        if net.get("trunk"):
            names = [f"pce/trunk/Dense_{i}" for i in range(n_hidden)] + [f"pce/{head}/Dense_0"]
        else:
            names = [f"pce/{head}/Dense_{i}" for i in range(n_hidden + 1)]
        h = h0
        for i, name in enumerate(names):
            h = h @ w[f"{name}/kernel"].astype(np.float64) + w[f"{name}/bias"]
            h = np.maximum(h, 0.0) if i < n_hidden else h
        out[head] = h[:, 0]
    p = 1.0 / (1.0 + np.exp(-np.clip(out["feas"] / net["temperature"], -30, 30)))
    c = out["cost"] * float(w["pce/norm/c_std"]) + float(w["pce/norm/c_mean"])
    return p, np.clip(c, 0.0, net["fail_cost"] - 1.0)


def test_numpy_forward_matches_a_plain_float64_reference_where_inputs_are_clipped(trained):
    """The fast forward (clip in raw units, standardisation folded into the first layers) is the
    network as trained."""
    _, pce = trained
    net, w = pce.network, pce.weights
    x = synthetic(400, 4).x * 3.0  # many inputs beyond 4 standard deviations
    z = (x - w["pce/norm/x_mean"]) / w["pce/norm/x_std"]
    assert net["zclip"] > 0 and (np.abs(z) > net["zclip"]).any(1).mean() > 0.5
    p_ref, c_ref = _reference_parts(net, w, x)
    p, c = pce.forward().parts(x)
    np.testing.assert_allclose(p, p_ref, atol=2e-5)
    np.testing.assert_allclose(c, c_ref, rtol=1e-4, atol=1e-3)


def test_a_shared_trunk_learns_exports_and_loads(tmp_path):
    from mjx_reorient.learn.export import unflatten, write_model
    from mjx_reorient.learn.infer import load_model
    from mjx_reorient.learn.pce_scene import train_scene_pce
    from mjx_reorient.learn.pce_scene_numpy import scene_weight_shapes

    tr, te = synthetic(3000, 0), synthetic(1500, 1)
    cfg = ScenePCEConfig(hidden=(64, 32), trunk=True, epochs=40, batch=128, lr=3e-3, min_steps=800)
    pce = train_scene_pce(cfg, tr.x, tr.cost, tr.success, tr.scene_id, seed=0)
    assert pce.network["trunk"] is True
    shapes = {k: v.shape for k, v in pce.weights.items()}
    assert shapes == scene_weight_shapes(pce.network)
    assert shapes["pce/trunk/Dense_1/kernel"] == (64, 32) and shapes["pce/feas/Dense_0/kernel"] == (
        32,
        1,
    )
    p, c = pce.forward().parts(te.x)
    assert (((p >= pce.network["p_threshold"]) == te.success).mean()) > 0.9
    ok = te.success
    assert (
        np.abs(c[ok] - te.cost[ok]).mean()
        < 0.6 * np.abs(np.median(tr.cost[tr.success]) - te.cost[ok]).mean()
    )
    p_ref, c_ref = _reference_parts(pce.network, pce.weights, te.x * 3.0)
    p3, c3 = pce.forward().parts(te.x * 3.0)
    np.testing.assert_allclose(p3, p_ref, atol=2e-5)
    np.testing.assert_allclose(c3, c_ref, rtol=1e-4, atol=1e-3)
    write_model(tmp_path / "m", unflatten(pce.weights, "pce"), pce.network)
    np.testing.assert_allclose(
        load_model(tmp_path / "m").pce(te.x), pce(te.x), rtol=1e-5, atol=1e-5
    )


def test_export_and_load_give_the_same_predictions(trained, tmp_path):
    from mjx_reorient.learn.export import unflatten, write_model
    from mjx_reorient.learn.infer import load_model

    _, pce = trained
    write_model(tmp_path / "m", unflatten(pce.weights, "pce"), pce.network)
    model = load_model(tmp_path / "m")
    assert model.features == sf.FEATURE_SET
    x = synthetic(200, 3).x
    np.testing.assert_allclose(model.pce(x), pce.forward()(x), rtol=1e-5, atol=1e-5)
    # a model of another feature set is refused
    import json

    from mjx_reorient.errors import InvalidModel

    mj = tmp_path / "m" / "model.json"
    meta = json.loads(mj.read_text())
    meta["networks"]["pce"]["features"] = "scene0"
    mj.write_text(json.dumps(meta))
    with pytest.raises(InvalidModel, match="features"):
        load_model(tmp_path / "m")


def test_gate_passes_a_model_that_wins_and_rejects_one_that_loses(trained, capsys):
    from mjx_reorient.learn.pce_stage import ModelView, gate_pce, view_of_scene

    tr, pce = trained
    te = synthetic(1500, 2)
    ok, table = gate_pce(view_of_scene(pce), tr, te, "stage I")
    assert ok, table
    assert set(table) == {
        "model",
        "constant",
        "knn",
        "straight_tcp",
        "straight_joint",
        "label_joint",
    }
    assert table["model"]["accuracy"] > table["constant"]["accuracy"]
    assert "REJECTED" not in capsys.readouterr().err

    class Coin:
        """A PCE that ignores its input: a coin flip for feasibility, a wrong cost."""

        def __call__(self, x):
            p, c = self.parts(x)
            return np.where(p >= 0.5, c, 20.0)

        def parts(self, x):
            rng = np.random.default_rng(0)
            return rng.uniform(size=len(x)), np.full(len(x), 15.0)

    bad = ModelView(Coin(), sf.FEATURE_SET, te.x.shape[1], 19.75)
    ok, table = gate_pce(bad, tr, te, "stage I")
    assert not ok
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "REJECTED stage I" in err and "accuracy" in err
    # against a previous stage: the same model does not pass a gate it must beat
    ok, _ = gate_pce(
        view_of_scene(pce), tr, te, "stage III", previous={"accuracy": 1.0, "mae_feasible": 0.0}
    )
    assert not ok


def test_segment_keys_describe_the_chain_segments():
    from mjx_reorient.search.pce_inputs import _describe

    class Book:
        goal_k = 30

    b = Book()
    assert _describe(b, ("pick", 4)) == (False, False, "start", 4)
    assert _describe(b, ("place0", 4, 30)) == (False, True, "start", 4)
    assert _describe(b, ("place0", 4, 7)) == (False, False, "start", 4)
    assert _describe(b, ("pick-i", 4, 7, 9)) == (True, False, 7, 9)
    assert _describe(b, ("pick-ij", 7, 9, 12, 3)) == (True, False, 12, 3)
    assert _describe(b, ("place-i", 12, 3)) == (False, True, 12, 3)
    assert _describe(b, ("place-ij", 7, 9, 12)) == (False, False, 7, 9)


def _solver_labels(path, seeds, objects, n, seed, learnable=True):
    """A solver-domain labels folder (the arrays batch.labels writes) whose segments fail when the
    grasp is low over the table (learnable) or at random (not)."""
    import json

    rng = np.random.default_rng(seed)
    path.mkdir(parents=True)
    cfg = {
        "n_train": n,
        "n_test": n,
        "scene_seeds": list(seeds),
        "objects": objects,
        "n_clutter": 5,
    }
    (path / "config.json").write_text(json.dumps({"config": cfg}))
    from mjx_reorient.batch.label_features import scene_geometries
    from mjx_reorient.geometry import invert, matrix_to_pose, pose_to_matrix

    geo = scene_geometries(path, range(len(seeds)))
    for split in ("train", "test"):
        yaw = rng.uniform(-np.pi, np.pi, (2, n))
        # gripper down, yawed: the quaternion of Rx(pi) then Rz(yaw), w-first
        quat = lambda y: np.stack([0 * y, np.cos(y / 2), np.sin(y / 2), 0 * y], 1)  # noqa: E731
        start = np.concatenate(
            [rng.uniform([0.3, -0.3, 0.05], [0.6, 0.3, 0.3], (n, 3)), quat(yaw[0])], 1
        )
        goal = np.concatenate(
            [rng.uniform([0.3, -0.3, 0.0], [0.6, 0.3, 0.3], (n, 3)), quat(yaw[1])], 1
        )
        kind = rng.integers(0, 3, n)
        sid = rng.integers(0, len(seeds), n)
        pa, pb = rng.integers(0, 5, n), rng.integers(0, 5, n)
        for r in np.flatnonzero(kind == 2):  # a carry keeps the object in the hand
            poses = geo[int(sid[r])][1]
            t = pose_to_matrix(poses[pb[r]]) @ invert(pose_to_matrix(poses[pa[r]]))
            goal[r] = matrix_to_pose(t @ pose_to_matrix(start[r]))
        dist = np.linalg.norm(goal[:, :3] - start[:, :3], axis=1)
        ok = goal[:, 2] > 0.1 if learnable else rng.uniform(size=n) < 0.7
        cost = 2.0 + 20.0 * dist**2 + 3.0 * (kind == 2) if learnable else rng.uniform(2, 12, n)
        cost = np.where(ok, cost, 20.0)
        np.savez(
            path / f"{split}.npz",
            kind=kind,
            scene_id=sid,
            pose_a=pa,
            pose_b=pb,
            start_pose=start,
            goal_pose=goal,
            final_retreat=rng.uniform(size=n) < 0.2,
            width=np.full(n, 0.04),
            cost=cost.astype(np.float32),
            success=ok,
            object_name=np.array(["x"] * n),
            q_start=np.full((n, 7), np.nan),
            q_goal=np.full((n, 7), np.nan),
        )
    return path


@pytest.mark.slow
@pytest.mark.parametrize("learnable", [True, False])
def test_train_gates_stage_one_and_exports_only_a_winner(tmp_path, learnable, capsys):
    from dataclasses import replace

    from mjx_reorient.learn.config import preset
    from mjx_reorient.learn.infer import load_model
    from mjx_reorient.learn.train import train

    tr = _solver_labels(tmp_path / "tr", (0, 1, 2, 3, 4, 5), "train", 1500, 0, learnable)
    un = _solver_labels(tmp_path / "un", (9500, 9501), "test", 600, 1, learnable)
    cfg = preset("small", labels_dir=str(tr), unseen_dir=str(un), out_dir=str(tmp_path / "runs"))
    cfg = replace(
        cfg, name="g", stages=(1,), scene_pce=ScenePCEConfig(hidden=(64,), min_steps=1500)
    )
    s = train(cfg, show_progress=False)
    err = capsys.readouterr().err
    ev = s.eval["stage1"]
    assert set(ev["table"]) >= {"model", "constant", "knn", "straight_tcp"}
    if learnable:
        assert ev["gate"]["passed"] and "REJECTED" not in err, (err, ev["table"])
        model = load_model(s.model_dir)
        assert model.features == sf.FEATURE_SET
        prov = model.meta["provenance"]["eval_pce"]["stage1"]
        assert prov["table"]["model"]["accuracy"] == ev["table"]["model"]["accuracy"]
        assert prov["train"]["folders"][0]["rows"] == 1500
    else:
        assert not ev["gate"]["passed"] and s.model_dir is None
        assert "REJECTED stage I" in err
