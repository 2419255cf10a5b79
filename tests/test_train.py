"""The training driver: run folder, logs, checkpoints, kill and resume, the tyro CLI."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from test_pce import write_labels

from mjx_reorient.cli.main import main
from mjx_reorient.errors import InvalidConfig, MissingCheckpoint
from mjx_reorient.learn.checkpoint import Checkpointer
from mjx_reorient.learn.config import PCEConfig, TrainConfig, preset
from mjx_reorient.learn.run import Interrupted, read_metrics
from mjx_reorient.learn.train import train


def _weights(model_dir):
    with np.load(model_dir / "weights.npz") as z:
        return {k: z[k] for k in z.files}


def test_kill_and_resume_equals_uninterrupted(tmp_path):
    labels = write_labels(tmp_path / "labels", n_train=256, n_test=64)
    cfg = TrainConfig(
        pce=PCEConfig(hidden=(16, 8), epochs=12, ckpt_every=4, log_every=2),
        labels_dir=str(labels),
        out_dir=str(tmp_path / "runs"),
        name="whole",
        stages=(1,),
    )
    whole = train(cfg, show_progress=False)
    killed = replace(cfg, name="killed")
    with pytest.raises(Interrupted):
        train(killed, show_progress=False, stop_after=5)  # killed after epoch 5; last ckpt: 4
    ck = Checkpointer(tmp_path / "runs" / "killed" / "ckpt")
    assert ck.steps("pce") == [4]
    resumed = train(killed, show_progress=False)
    a, b = _weights(whole.model_dir), _weights(resumed.model_dir)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    rows = read_metrics(resumed.run_dir / "logs" / "pce" / "metrics.csv")
    assert [int(r["step"]) for r in rows] == [2, 4, 6, 8, 10, 12]
    assert all(np.diff([r["wall_s"] for r in rows]) >= 0)
    assert Checkpointer(resumed.run_dir / "ckpt").steps("pce") == [4, 8, 12]
    d = resumed.run_dir
    assert (d / "config.json").is_file() and (d / "plots" / "pce.png").is_file()
    assert list((d / "logs" / "pce").glob("events.out.tfevents.*"))
    assert json.loads((d / "ckpt" / "pce" / "000000000012" / "network.json").read_text())[
        "hidden"
    ] == [16, 8]
    # same run name with another config is refused
    with pytest.raises(InvalidConfig, match="different config"):
        train(replace(killed, pce=replace(cfg.pce, lr=0.5)), show_progress=False)


def test_incomplete_checkpoint_is_ignored(tmp_path):
    import jax.numpy as jnp

    ck = Checkpointer(tmp_path / "ckpt", keep=2)
    state = {"w": jnp.arange(3.0)}
    for step in (1, 2, 3):
        ck.save("s", step, state, {"kind": "t"})
    assert ck.steps("s") == [2, 3]
    (tmp_path / "ckpt" / "s" / "000000000009" / "state").mkdir(parents=True)  # killed mid-save
    assert ck.latest_step("s") == 3
    restored, step, net, _ = ck.restore("s", state)
    assert step == 3 and net == {"kind": "t"} and np.allclose(restored["w"], [0, 1, 2])
    with pytest.raises(MissingCheckpoint):
        ck.restore("other", state)


def test_cli_train_with_tyro_overrides(tmp_path, capsys):
    labels = write_labels(tmp_path / "labels", n_train=128, n_test=64)
    argv = [
        "train",
        "--preset",
        "small",
        "--no-progress",
        "--stages",
        "1",
        "--labels-dir",
        str(labels),
        "--out-dir",
        str(tmp_path / "runs"),
        "--name",
        "cli",
        "--pce.epochs",
        "3",
        "--pce.encoding",
        "auto",
        "--pce.hidden",
        "12",
        "6",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "PCE on test" in out and "model" in out
    cfg = json.loads((tmp_path / "runs" / "cli" / "config.json").read_text())
    assert (
        cfg["pce"]["hidden"] == [12, 6] and cfg["pce"]["epochs"] == 3 and cfg["preset"] == "small"
    )
    assert main(["train", "--preset", "huge"]) == 2
    assert "preset" in capsys.readouterr().err
    assert (
        main(["train", "--no-progress", "--stages", "1", "--labels-dir", str(tmp_path / "no")]) == 2
    )
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_presets_and_config_round_trip():
    for name in ("small", "full"):
        c = preset(name)
        assert c.preset == name and c.pce.hidden == (100, 10)
        assert TrainConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    assert preset("small").dqn.gamma == 0.9 and preset("small").dqn.eps_start == 0.5
    with pytest.raises(InvalidConfig):
        TrainConfig(stages=(4,))
    with pytest.raises(InvalidConfig):
        TrainConfig.from_dict({"nonsense": 1})


def test_logger_widens_for_new_metrics_and_resume_drops_rows(tmp_path):
    from mjx_reorient.learn.run import StageLogger

    lg = StageLogger(tmp_path / "s", tensorboard=False)
    lg.log(1, reward=1.0)
    lg.log(2, reward=2.0, greedy=0.5)
    lg.log(3, reward=3.0)
    lg.close()
    rows = read_metrics(tmp_path / "s" / "metrics.csv")
    assert [r["step"] for r in rows] == [1, 2, 3]
    assert np.isnan(rows[0]["greedy"]) and rows[1]["greedy"] == 0.5
    lg = StageLogger(tmp_path / "s", resume_step=2, tensorboard=False)
    assert lg.wall() >= rows[1]["wall_s"]
    lg.log(3, reward=4.0)
    rows = read_metrics(tmp_path / "s" / "metrics.csv")
    assert [(r["step"], r["reward"]) for r in rows] == [(1, 1.0), (2, 2.0), (3, 4.0)]
