"""CLI smoke tests: subcommands run and bad input gives one error line and a non-zero exit."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest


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


# ---------------------------------------------------------------------------------------------
# solve / check / execute: exit codes (solve: 0 solved, 3 no solution, 2 bad input; check: 0 a
# valid solution, 1 errors or no solution)


def _box_problem_file(tmp_path):
    sys.path.insert(0, str(Path(__file__).parent))
    from plan_builders import box_problem

    from mjx_reorient.world.problem import save_problem

    return save_problem(box_problem(), tmp_path / "box" / "problem.json")


def _main(*args) -> int:
    from mjx_reorient.cli.main import main

    return main(list(args))


def test_solve_exit_codes(tmp_path, capsys):
    prob = _box_problem_file(tmp_path)
    out = str(tmp_path / "s.json")
    r = run("solve", str(prob), "--budget", "4", "--max-grasps", "1", "--out", out)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.startswith("solved:")
    assert _main("check", out) == 0
    assert capsys.readouterr().out.startswith("ok:")
    # A budget too small for any sequence: no solution, exit 3, the plan is written with its reason.
    r = run("solve", str(prob), "--budget", "0.0001", "--out", str(tmp_path / "n.json"))
    assert r.returncode == 3, r.stdout + r.stderr
    assert r.stdout.startswith("no_solution: ") and "Traceback" not in r.stderr
    plan = json.loads((tmp_path / "n.json").read_text())
    assert plan["status"] == "no_solution" and plan["reason"]
    # check of a plan without a solution: one line, exit 1
    r = run("check", str(tmp_path / "n.json"))
    assert r.returncode == 1, r.stdout + r.stderr
    assert len(r.stdout.strip().splitlines()) == 1 and "no solution" in r.stdout
    # bad input: exit 2 and one line
    for args in (
        ("solve", str(tmp_path / "missing.json"), "--out", str(tmp_path / "x.json")),
        ("solve", str(prob), "--budget", "-1", "--out", str(tmp_path / "x.json")),
    ):
        assert _main(*args) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "error" in err, err


@pytest.fixture(scope="module")
def saved_plan(tmp_path_factory):
    """A valid pick-and-place plan of the box (the test-only IK builder), saved with its files."""
    sys.path.insert(0, str(Path(__file__).parent))
    from plan_builders import box_problem, make_plan, pick_place_parts, pick_place_steps

    from mjx_reorient.motion.plan import save_plan

    problem = box_problem()
    plan = make_plan(problem, pick_place_steps(pick_place_parts(problem)))
    return save_plan(plan, tmp_path_factory.mktemp("plan") / "p.json", problem), problem


def test_check_exit_codes_and_scene_file(saved_plan, tmp_path, capsys):
    from mjx_reorient.motion.plan import plan_paths
    from mjx_reorient.world.problem import Clutter
    from mjx_reorient.world.scene import write_scene_xml

    path, problem = saved_plan
    assert _main("check", str(path)) == 0
    assert capsys.readouterr().out.startswith("ok:")
    # a plan with errors: exit 1, one "error:" line per broken rule
    data = json.loads(path.read_text())
    data["steps"][0]["q"][-1][0] += 0.3
    copy = tmp_path / "copy"
    shutil.copytree(path.parent, copy)
    (copy / "bad.json").write_text(json.dumps(data))
    assert _main("check", str(copy / "bad.json")) == 1
    cap = capsys.readouterr()
    assert cap.out.startswith("error: ") and "rad apart" in cap.out, cap
    # the scene field: missing, naming a missing file, or a scene of another problem
    data = json.loads(path.read_text())
    for mutate, message in (
        (lambda d: d.pop("scene"), '"scene" must name the scene'),
        (lambda d: d.update(scene="nowhere.xml"), "not found"),
    ):
        d = dict(data)
        mutate(d)
        (copy / "s.json").write_text(json.dumps(d))
        assert _main("check", str(copy / "s.json")) == 1
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    # the plan's own files, but the scene MJCF of the same problem with one more clutter box
    box = Clutter(
        pose=np.array([0.3, 0.3, 0.02, 1.0, 0, 0, 0]),
        half_size=(0.02, 0.02, 0.02),
        source={"box": [0.02, 0.02, 0.02]},
    )
    moved = tmp_path / "moved"
    shutil.copytree(path.parent, moved)
    write_scene_xml(dataclasses.replace(problem, clutter=(box,)), moved / plan_paths(path)[2].name)
    assert _main("check", str(moved / path.name)) == 1
    err = capsys.readouterr().err
    assert "does not match problem file" in err and len(err.strip().splitlines()) == 1, err
    assert _main("execute", str(moved / path.name)) == 1
