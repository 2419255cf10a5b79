"""CLI smoke tests: subcommands run and bad input gives one error line and a non-zero exit."""

from __future__ import annotations

import json
import subprocess
import sys

import mujoco


def run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "mjx_reorient.cli.main", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=600,
    )


def test_help():
    r = run("--help")
    assert r.returncode == 0
    for sub in ("demo", "scene", "sample-problem", "candidates"):
        assert sub in r.stdout


def test_sample_problem_scene_candidates(tmp_path):
    r = run("sample-problem", "--seed", "5", "--out", str(tmp_path / "p"))
    assert r.returncode == 0, r.stderr
    prob = tmp_path / "p" / "problem.json"
    assert json.loads(prob.read_text())["format"] == "mjx_reorient.problem/1"
    r = run("scene", str(prob), "--out", str(tmp_path / "s" / "scene.xml"))
    assert r.returncode == 0, r.stderr
    mujoco.MjModel.from_xml_path(str(tmp_path / "s" / "scene.xml"))
    r = run("candidates", str(prob), "--json")
    assert r.returncode == 0, r.stderr
    poses = json.loads(r.stdout)
    assert len(poses) >= 2 and all(len(p) == 7 for p in poses)


def test_bad_problem_one_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps(
            {
                "format": "mjx_reorient.problem/1",
                "object": {"library": "box_00"},
                "start_pose": [0.5, 0, 0.1, 1, 0, 0, 0],
                "goal_pose": [0.5, 0, float("nan"), 1, 0, 0, 0],
            }
        )
    )
    r = run("scene", str(bad), "--out", str(tmp_path / "x.xml"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = run("scene", str(tmp_path / "missing.json"), "--out", str(tmp_path / "x.xml"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
