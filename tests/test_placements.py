"""Tests of stable placements and reorientation candidates."""

from __future__ import annotations

import numpy as np
import pytest

from mjx_reorient.errors import InvalidPose
from mjx_reorient.geometry import pose_to_matrix, rotation_angle
from mjx_reorient.world.library import library_names, load_library_object
from mjx_reorient.world.placements import (
    candidate_poses,
    candidate_set,
    check_resting,
    is_statically_stable,
    measure_stability,
    resting_height,
    stable_placements,
)

START = np.array([0.45, -0.1, 0.0, 1.0, 0.0, 0.0, 0.0])
GOAL = np.array([0.5, 0.2, 0.05, 0.0, 1.0, 0.0, 0.0])


def _lowest(obj, pose):
    t = pose_to_matrix(pose)
    pts = np.concatenate([obj.hull_vertices, np.asarray(obj.mesh.vertices)])
    return (pts @ t[:3, :3].T + t[:3, 3])[:, 2].min()


@pytest.mark.parametrize("table", [0.0, 0.3])
def test_every_candidate_rests_on_the_table(table):
    for name in library_names():
        obj = load_library_object(name)
        start = START.copy()
        start[2] += table
        cs = candidate_set(obj, start, GOAL, table_height=table)
        for pose in cs.poses[~cs.is_goal]:
            low = _lowest(obj, pose)
            assert abs(low - table) < 1e-3, (name, low)
            assert low >= table - 1e-9, (name, "penetrates")
            assert check_resting(obj, pose, table) is None
            assert np.allclose(pose[:2], start[:2])
            assert is_statically_stable(obj, pose, table), name


def test_candidate_set_layout():
    obj = load_library_object("box_05")
    cs = candidate_set(obj, START, GOAL, m=5, n=6)
    k = len(stable_placements(obj))
    assert k == 3  # six faces, opposite ones identical by symmetry
    assert cs.poses.shape == (k * 6 + 1, 7)
    assert np.array_equal(cs.poses[-1], GOAL)
    assert cs.is_goal.tolist() == [False] * (k * 6) + [True]
    assert cs.normal_index[-1] == -1
    # Rotations about the vertical: same normal, yaw steps of 60 degrees.
    rows = cs.poses[cs.normal_index == cs.normal_index[0]]
    r = pose_to_matrix(rows)[:, :3, :3]
    assert np.allclose(np.rad2deg(rotation_angle(r[0], r[1])), 60.0, atol=1e-6)
    assert np.allclose(r[0][2], r[1][2])  # the object's up direction is shared
    assert np.array_equal(candidate_poses(obj, START, GOAL), cs.poses)


def test_m_normals_sampled_deterministically():
    obj = load_library_object("blob_08")
    sp = stable_placements(obj)
    assert len(sp) > 5
    a = candidate_set(obj, START, GOAL, m=5, n=6, seed=3)
    b = candidate_set(obj, START, GOAL, m=5, n=6, seed=3)
    assert np.array_equal(a.poses, b.poses)
    assert a.poses.shape == (31, 7)
    assert len(set(a.normal_index[:-1].tolist())) == 5
    top = candidate_set(obj, START, GOAL, m=5, n=6, seed=None)
    assert sorted(set(top.normal_index[:-1].tolist())) == [0, 1, 2, 3, 4]


def test_symmetric_placements_are_merged():
    # A 20-sided cylinder: on its side and on an end face, nothing else.
    sp = stable_placements(load_library_object("cylinder_00"))
    assert len(sp) == 2
    assert np.isclose(sp.probs.sum(), 1.0)
    assert np.all(np.diff(sp.probs) <= 0)
    for obj_name in library_names():
        sp = stable_placements(load_library_object(obj_name))
        assert len(sp) >= 1
        cos = sp.normals @ sp.normals.T
        np.fill_diagonal(cos, -1.0)
        assert cos.max() < np.cos(np.deg2rad(10.0)), obj_name


def test_resting_height_and_check_resting():
    obj = load_library_object("box_00")
    h = resting_height(obj, np.eye(3), 0.1)
    assert h == pytest.approx(0.1 + obj.extents[2] / 2)
    pose = np.array([0.0, 0.0, h, 1.0, 0.0, 0.0, 0.0])
    assert check_resting(obj, pose, 0.1) is None
    assert "floating 12.0 mm" in check_resting(obj, pose + [0, 0, 0.012, 0, 0, 0, 0], 0.1)
    assert "penetrating the table by 5.0 mm" in check_resting(
        obj, pose - [0, 0, 0.005, 0, 0, 0, 0], 0.1
    )
    with pytest.raises(InvalidPose):
        check_resting(obj, [0, 0, 0, 2, 0, 0, 0], 0.0)


def test_static_stability():
    obj = load_library_object("pill_00")
    upright = np.array([0, 0, resting_height(obj, np.eye(3)), 1.0, 0, 0, 0])
    assert check_resting(obj, upright) is None
    assert not is_statically_stable(obj, upright)  # balanced on a hemispherical end's pole
    on_side = candidate_poses(obj, START, GOAL)[0]
    assert is_statically_stable(obj, on_side)


def test_candidates_stay_put_in_simulation_sample():
    """Every non-goal candidate of every 6th library object, released 1 deg off, settles."""
    from mjx_reorient.world.library import library_names

    result = measure_stability(library_names()[::6], duration=1.0)
    assert result["total"] > 14 * 6
    assert result["fraction"] >= 0.95, result["failures"][:20]


@pytest.mark.slow
def test_candidates_stay_put_in_simulation(capsys):
    """Every non-goal candidate of the whole library, released 1 deg off, settles in place."""
    result = measure_stability(duration=1.0)
    with capsys.disabled():
        print(
            f"\nstability: {result['stable']}/{result['total']} candidates "
            f"({100 * result['fraction']:.1f}%) moved < 5 mm and < 3 deg in 1 s "
            f"[{result['seconds']:.1f} s]"
        )
    assert result["total"] > 90 * 6
    assert result["fraction"] >= 0.95, result["failures"][:20]


@pytest.mark.slow
def test_all_placements_stay_put_harder(capsys):
    """Every kept placement (not only m=5 sampled ones), released 2 deg off, for 2 s."""
    result = measure_stability(m=1000, duration=2.0, tilt=np.deg2rad(2.0))
    with capsys.disabled():
        print(
            f"\nstability (all placements, 2 deg tilt, 2 s): {result['stable']}/{result['total']}"
            f" ({100 * result['fraction']:.1f}%) [{result['seconds']:.1f} s]"
        )
    assert result["fraction"] >= 0.95, result["failures"][:20]


def test_decomposed_user_mesh_rests_on_its_true_surface(tmp_path, monkeypatch):
    """A cup's CoACD pieces leave its stable placements on the true surface's hull: upright and
    upside down among them, every candidate's lowest true vertex on the table, no piece below."""
    import trimesh

    from mjx_reorient.world.decomposition import DecompositionConfig
    from mjx_reorient.world.objects import load_mesh_object

    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path / "cache"))
    profile = np.array([[0, 0], [0.03, 0], [0.03, 0.06], [0.025, 0.06], [0.025, 0.006], [0, 0.006]])
    trimesh.creation.revolve(profile, sections=12).export(tmp_path / "cup.stl")
    fast = DecompositionConfig(resolution=300, mcts_iterations=20, mcts_nodes=10, threshold=0.1)
    obj = load_mesh_object(tmp_path / "cup.stl", decomposition=fast)
    assert len(obj.hulls) > 1
    sp = stable_placements(obj)
    ups = sp.rotations[:, 2, 2]  # world z of the cup's axis
    assert ups.max() > 0.99 and ups.min() < -0.99
    cs = candidate_set(obj, START, GOAL, m=5, n=2)
    for pose in cs.poses[~cs.is_goal]:
        t = pose_to_matrix(pose)
        true_low = (np.asarray(obj.mesh.vertices) @ t[:3, :3].T + t[:3, 3])[:, 2].min()
        assert abs(true_low) < 1e-9
        assert (obj.hull_vertices @ t[:3, :3].T + t[:3, 3])[:, 2].min() >= -1e-7
        assert check_resting(obj, pose) is None
