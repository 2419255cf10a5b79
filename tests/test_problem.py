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


# --- resting on the true surface -------------------------------------------------------------


@pytest.mark.parametrize("dz, word", [(0.003, "down"), (-0.002, "up"), (0.0049, "down")])
def test_near_resting_pose_is_snapped(tmp_path, problem, dz, word):
    d = problem.to_dict()
    d["goal_pose"][2] += dz
    p = load_problem(_write(tmp_path, d))
    assert p.goal_pose[2] == pytest.approx(problem.goal_pose[2], abs=1e-9)
    assert p.notes == (f"goal_pose: snapped {abs(dz) * 1000:.1f} mm {word} onto the table",)
    assert load_problem(save_problem(p, tmp_path / "fixed.json")).notes == ()


@pytest.mark.parametrize("dz, text", [(0.006, "floating 6.0 mm"), (-0.0051, "penetrating")])
def test_beyond_snap_tolerance_is_refused(tmp_path, problem, dz, text):
    d = problem.to_dict()
    d["start_pose"][2] += dz
    with pytest.raises(InvalidPose, match=f"start_pose: {text}.*at most 5 mm is snapped"):
        load_problem(_write(tmp_path, d))


def test_exact_problem_has_no_notes(tmp_path, problem):
    assert problem.notes == ()
    assert load_problem(save_problem(problem, tmp_path / "p.json")).notes == ()


def test_clutter_is_snapped_too(tmp_path, problem):
    d = problem.to_dict()
    d["clutter"] = [{"box": [0.02, 0.02, 0.02], "pose": [0.3, -0.45, 0.0215, 1, 0, 0, 0]}]
    p = load_problem(_write(tmp_path, d))
    assert p.clutter[0].pose[2] == pytest.approx(0.02)
    assert p.notes == ("clutter[0]: snapped 1.5 mm down onto the table",)


def test_resting_judged_on_the_true_surface(tmp_path, problem):
    """A dense round mesh whose lowest vertex touches the table rests, whatever its pieces."""
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.03)  # 2562 vertices
    ball.export(tmp_path / "ball.stl")
    low = float(np.min(ball.vertices[:, 2]))
    d = problem.to_dict()
    d["object"] = {"mesh": "ball.stl"}
    d["clutter"] = []
    d["start_pose"] = [0.5, 0.0, -low, 1, 0, 0, 0]
    d["goal_pose"] = [0.5, 0.2, -low, 1, 0, 0, 0]
    p = load_problem(_write(tmp_path, d))
    assert p.notes == ()
    assert np.isclose(p.obj.support[:, 2].min(), low, atol=1e-6)
    # No collision piece reaches below the true surface's lowest point.
    assert min(float(np.min(h.vertices[:, 2])) for h in p.obj.hulls) >= low - 1e-7


def test_clutter_on_the_goal_is_refused(tmp_path, problem):
    d = problem.to_dict()
    g = d["goal_pose"]
    d["clutter"] = [{"box": [0.02, 0.02, 0.02], "pose": [g[0], g[1], 0.02, 1, 0, 0, 0]}]
    with pytest.raises(InvalidProblem, match=r"clutter\[0\] overlaps the object's goal pose"):
        load_problem(_write(tmp_path, d))


def test_cli_prints_snap_notes(tmp_path, problem, capsys):
    from mjx_reorient.cli.main import main

    d = problem.to_dict()
    d["start_pose"][2] -= 0.0021
    assert main(["candidates", str(_write(tmp_path, d)), "--m", "1", "--n", "1"]) == 0
    err = capsys.readouterr().err
    assert err == (
        "mjx-reorient candidates: warning: start_pose: snapped 2.1 mm up onto the table\n"
    )


def test_cli_directory_as_mesh(tmp_path, problem, capsys):
    from mjx_reorient.cli.main import main

    (tmp_path / "mesh.obj").mkdir()
    d = problem.to_dict()
    d["object"] = {"mesh": "mesh.obj"}
    assert main(["scene", str(_write(tmp_path, d)), "--out", str(tmp_path / "s.xml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("mesh.obj: is a directory, not a mesh file") and "\n" not in err
