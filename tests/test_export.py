"""Export and the numpy-only loader: round trips, the numpy forward against Flax, bad models."""

from __future__ import annotations

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_pce import write_labels

from mjx_reorient.cli.main import main
from mjx_reorient.errors import InvalidModel, MissingCheckpoint
from mjx_reorient.learn.config import PCEConfig, TrainConfig
from mjx_reorient.learn.export import export_run, unflatten, write_model
from mjx_reorient.learn.infer import load_model
from mjx_reorient.learn.pce import PCEParams
from mjx_reorient.learn.train import train


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    labels = write_labels(root / "labels", n_train=256, n_test=128)
    cfg = TrainConfig(
        pce=PCEConfig(hidden=(24, 8), epochs=6, ckpt_every=3, log_every=2, activation="gelu"),
        labels_dir=str(labels),
        out_dir=str(root / "runs"),
        name="r",
        stages=(1,),
    )
    s = train(cfg, show_progress=False)
    return root, labels, s


def test_export_load_round_trip_numpy_equals_flax(trained):
    root, labels, s = trained
    assert s.model_dir is not None and (s.model_dir / "model.json").is_file()
    m = load_model(s.model_dir)
    assert m.encoding == "euler" and m.input_dim == 12 and not m.has_rpp
    p = PCEParams.from_tree(unflatten(m.weights, "pce"), m.meta["networks"]["pce"])
    x = np.random.default_rng(0).uniform(-1, 1, (300, 12)).astype(np.float32)
    np.testing.assert_allclose(m.pce(x), np.asarray(jax.jit(p.__call__)(jnp.asarray(x))), atol=1e-4)
    assert m.pce(x).dtype == np.float32 and m.pce(x[:1]).shape == (1,)
    assert m.meta["provenance"]["config"]["pce"]["hidden"] == [24, 8]
    assert "test" in m.meta["provenance"]["eval_pce"]
    # a second export of the same run gives the same weights
    out2 = export_run(s.run_dir, root / "m2")
    assert json.loads(out2.read_text())["weights"]["sha256"] == m.meta["weights"]["sha256"]
    with pytest.raises(InvalidModel, match="expects"):
        m.pce(x[:, :5])
    with pytest.raises(InvalidModel, match="no RPP"):
        m.rpp_q(None, np.zeros((3, 7)))


def test_bad_models_give_one_clear_error(trained, tmp_path):
    root, _, s = trained
    with pytest.raises(InvalidModel, match="no such model folder"):
        load_model(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InvalidModel, match="no model.json"):
        load_model(tmp_path / "empty")

    def copy(name):
        d = tmp_path / name
        d.mkdir()
        for f in ("model.json", "weights.npz"):
            (d / f).write_bytes((s.model_dir / f).read_bytes())
        return d

    d = copy("trunc_w")
    data = (d / "weights.npz").read_bytes()
    (d / "weights.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(InvalidModel, match="truncated"):
        load_model(d)
    d = copy("trunc_j")
    text = (d / "model.json").read_text()
    (d / "model.json").write_text(text[: len(text) // 2])
    with pytest.raises(InvalidModel, match="truncated"):
        load_model(d)
    d = copy("nosum")  # truncated weights without a checksum: the zip reader notices
    meta = json.loads((d / "model.json").read_text())
    meta["weights"]["sha256"] = ""
    (d / "model.json").write_text(json.dumps(meta))
    (d / "weights.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(InvalidModel):
        load_model(d)
    d = copy("mismatch")
    meta = json.loads((d / "model.json").read_text())
    meta["networks"]["pce"]["hidden"] = [32, 8]
    (d / "model.json").write_text(json.dumps(meta))
    with pytest.raises(InvalidModel, match="shape"):
        load_model(d)
    d = copy("format")
    meta["format"] = "mjx_reorient.model/0"
    (d / "model.json").write_text(json.dumps(meta))
    with pytest.raises(InvalidModel, match="format"):
        load_model(d)
    with pytest.raises(MissingCheckpoint):
        export_run(tmp_path / "norun", tmp_path / "x")
    with pytest.raises(MissingCheckpoint, match="no finished PCE"):
        export_run(tmp_path / "empty", tmp_path / "x")
    with pytest.raises(InvalidModel):
        write_model(tmp_path / "w", {"params": {}, "norm": {}}, {"encoding": "euler"}, rpp={})


def test_cli_export_and_eval_pce(trained, tmp_path, capsys):
    root, labels, s = trained
    out = tmp_path / "model"
    assert main(["export", str(s.run_dir), "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert main(["eval-pce", str(out), str(labels), "--json", "--repeats", "2"]) == 0
    ev = json.loads(capsys.readouterr().out)
    for k in ("success_rate", "avg_error", "ms_per_prediction", "n", "ms_per_prediction_jax"):
        assert k in ev
    assert ev["n"] == 128 and 0 <= ev["success_rate"] <= 100
    assert main(["eval-pce", str(out), str(labels), "--no-jax", "--repeats", "2"]) == 0
    assert "success prediction rate" in capsys.readouterr().out
    assert main(["eval-pce", str(tmp_path / "nope"), str(labels)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "InvalidModel" not in err[0] and "no such model folder" in err[0]
    assert main(["export", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_infer_imports_no_jax(trained):
    _, _, s = trained
    code = (
        "import sys; from mjx_reorient.learn.infer import load_model; "
        f"m = load_model({str(s.model_dir)!r}); import numpy as np; "
        "m.pce(np.zeros((2, 12), np.float32)); "
        "bad = [k for k in ('jax', 'flax', 'optax', 'orbax') if k in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_merge_pce_keeps_the_base_folders_solver_settings(trained, tmp_path):
    """Rebuilding ``models/default`` (``merge_pce`` into itself) keeps ``"solver"`` (pce_from)."""
    from mjx_reorient.learn.export import merge_pce

    root, _labels, s = trained
    base = tmp_path / "base"
    export_run(s.run_dir, base)
    meta = json.loads((base / "model.json").read_text())
    meta["solver"] = {"pce_from": "first_plan"}
    (base / "model.json").write_text(json.dumps(meta))
    (base / "README.md").write_text("kept")
    merge_pce(s.run_dir, base, base)
    out = json.loads((base / "model.json").read_text())
    assert out["solver"] == {"pce_from": "first_plan"}
    assert (base / "README.md").read_text() == "kept"
    assert load_model(base).pce(np.zeros((2, 12), np.float32)).shape == (2,)
    merge_pce(s.run_dir, root / "m2", tmp_path / "plain")  # a base without it gets none
    assert "solver" not in json.loads((tmp_path / "plain" / "model.json").read_text())
