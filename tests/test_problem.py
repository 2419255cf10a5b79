"""Problem files: round trip, defaults, and one clear error for each kind of bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mjx_reorient.errors import InvalidMesh, InvalidPose, InvalidProblem
from mjx_reorient.world.problem import load_problem, sample_problem, save_problem
from mjx_reorient.world.robot import HOME_Q


@pytest.fixture(scope="module")
def problem():
    return sample_problem(3)


def _write(tmp_path, data, name="p.json"):
    p = tmp_path / name
    p.write_text(json.dumps(data))
    return p


def test_sample_problem_is_deterministic_and_valid(problem):
    again = sample_problem(3)
    assert np.allclose(problem.start_pose, again.start_pose)
    assert np.allclose(problem.goal_pose, again.goal_pose)
    assert len(problem.clutter) >= 5
    assert [c.pose.tolist() for c in problem.clutter] == [c.pose.tolist() for c in again.clutter]
    other = sample_problem(4)
    assert not np.allclose(problem.start_pose, other.start_pose)


def test_round_trip(tmp_path, problem):
    path = save_problem(problem, tmp_path / "prob.json")
    back = load_problem(path)
    assert np.allclose(back.start_pose, problem.start_pose)
    assert np.allclose(back.goal_pose, problem.goal_pose)
    assert len(back.clutter) == len(problem.clutter)
    assert back.obj.name == problem.obj.name


def test_defaults(tmp_path, problem):
    d = problem.to_dict()
    d.pop("table")
    d.pop("clutter")
    d.pop("robot_q")
    back = load_problem(_write(tmp_path, d))
    assert np.allclose(back.robot_q, HOME_Q)
    assert back.clutter == ()


def test_mesh_object_relative_path(tmp_path, problem):
    import trimesh

    mesh_dir = tmp_path / "meshes"
    mesh_dir.mkdir()
    trimesh.creation.box(extents=[4.0, 6.0, 2.0]).export(mesh_dir / "block.stl")
    d = problem.to_dict()
    d["object"] = {"mesh": "meshes/block.stl", "scale": 0.01}
    d["start_pose"] = [0.5, 0.0, 0.01, 1, 0, 0, 0]
    d["goal_pose"] = [0.5, 0.2, 0.01, 1, 0, 0, 0]
    d["clutter"] = []
    p = load_problem(_write(tmp_path, d))
    assert np.allclose(p.obj.mesh.extents, [0.04, 0.06, 0.02], atol=1e-6)
    out = save_problem(p, tmp_path / "sub" / "copy.json")
    assert json.loads(out.read_text())["object"]["mesh"] == "../meshes/block.stl"
    assert load_problem(out).obj.mesh.extents[0] == pytest.approx(0.04)


@pytest.mark.parametrize(
    "mutate, error, text",
    [
        (lambda d: d.update(format="other/1"), InvalidProblem, "format"),
        (lambda d: d.pop("goal_pose"), InvalidProblem, "goal_pose"),
        (lambda d: d.update(start_pose=[0.5, 0, 0, float("nan"), 0, 0, 0]), InvalidPose, "NaN"),
        (lambda d: d.update(start_pose=d["start_pose"][:3] + [2.0, 0, 0, 0]), InvalidPose, "norm"),
        (
            lambda d: d["goal_pose"].__setitem__(2, d["goal_pose"][2] + 0.05),
            InvalidPose,
            "floating",
        ),
        (
            lambda d: d["goal_pose"].__setitem__(2, d["goal_pose"][2] - 0.05),
            InvalidPose,
            "penetrating",
        ),
        (lambda d: d["goal_pose"].__setitem__(0, 3.0), InvalidPose, "not on the table"),
        (lambda d: d.update(object={"mesh": "nope.obj"}), InvalidMesh, "nope.obj"),
        (lambda d: d.update(robot_q=[0, 0, 0, 0, 0, 0, 0]), InvalidProblem, "joint4"),
        (lambda d: d.update(extra=1), InvalidProblem, "unknown field"),
    ],
)
def test_bad_problems(tmp_path, problem, mutate, error, text):
    d = problem.to_dict()
    mutate(d)
    with pytest.raises(error, match=text):
        load_problem(_write(tmp_path, d))


def test_overlapping_clutter(tmp_path, problem):
    d = problem.to_dict()
    box = {"box": [0.03, 0.03, 0.03], "pose": [0.6, -0.3, 0.03, 1, 0, 0, 0]}
    d["clutter"] = [box, dict(box, pose=[0.62, -0.3, 0.03, 1, 0, 0, 0])]
    with pytest.raises(InvalidProblem, match="overlaps"):
        load_problem(_write(tmp_path, d))


def test_not_json(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(InvalidProblem, match="not valid JSON"):
        load_problem(p)
    with pytest.raises(InvalidProblem, match="cannot read"):
        load_problem(tmp_path / "missing.json")
