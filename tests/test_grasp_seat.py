"""The seat of grasps (issue 17 item 5, session 8): flat parallel pads cannot lie flat on two
faces that the closing line crosses at a slant; the grasp table plans with seated grasps first."""

from __future__ import annotations

import numpy as np
import pytest
from problem_files import FLAT, box_problem_file

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion import grasps
from mjx_reorient.motion.grasp_seat import seat_tilt, seated
from mjx_reorient.motion.grasp_table import GraspTable
from mjx_reorient.motion.sequence import Sequencer
from mjx_reorient.world.problem import load_problem

EXT = (0.12, 0.04, 0.03)


def _rot_z(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


def test_seat_tilt_of_parallel_and_wedge_faces():
    n1, n2 = np.array([[-1.0, 0, 0]]), np.array([[1.0, 0, 0]])  # parallel faces
    square = np.array([[1.0, 0, 0]])
    slant = (_rot_z(12.0) @ square.T).T
    assert seat_tilt(square, n1, n2)[0] == pytest.approx(0.0, abs=1e-7)
    assert np.degrees(seat_tilt(slant, n1, n2)[0]) == pytest.approx(12.0, abs=1e-6)
    # a wedge, faces 20 deg either way: the symmetric line is square to the bisector
    w1, w2 = (_rot_z(-20.0) @ n1.T).T, (_rot_z(20.0) @ n2.T).T
    assert seat_tilt(square, w1, w2)[0] == pytest.approx(0.0, abs=1e-7)
    assert np.degrees(seat_tilt(slant, w1, w2)[0]) == pytest.approx(12.0, abs=1e-6)


@pytest.fixture(scope="module")
def bar(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("seat")
    start = [0.5, 0.1, EXT[2] / 2, *FLAT]
    goal = [0.5, -0.15, EXT[2] / 2, 0.0, 1.0, 0.0, 0.0]
    return load_problem(box_problem_file(tmp, EXT, start, goal, mesh="bar", scale=1.0))


def _box_tilts(contacts) -> np.ndarray:
    """Degrees between each contact line and the nearest box axis (a box's opposite faces are
    parallel, so this is the seat tilt)."""
    line = contacts[:, 1] - contacts[:, 0]
    line /= np.linalg.norm(line, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.abs(line).max(axis=1), -1.0, 1.0)))


def test_seated_marks_the_slanted_lines_of_a_box(bar):
    assert grasps.GraspConfig().max_seat_tilt == pytest.approx(np.pi)  # off by default
    cfg = grasps.GraspConfig(n_surface_samples=400, max_seat_tilt=np.radians(5.0))
    gs = grasps.AntipodalGraspPlanner(cfg)._compute(bar.obj)
    tilt = _box_tilts(gs.contacts)
    ok = seated(bar.obj.mesh, gs.contacts, cfg.max_seat_tilt)
    assert (tilt > 10.0).sum() > 20 and (tilt < 1.0).sum() > 100  # both kinds exist
    away = np.abs(tilt - np.degrees(cfg.max_seat_tilt)) > 0.5
    assert np.array_equal(ok[away], tilt[away] <= np.degrees(cfg.max_seat_tilt))
    assert seated(bar.obj.mesh, gs.contacts, np.pi).all()


def test_table_plans_with_seated_grasps_first(bar):
    sq = Sequencer(bar)
    table = GraspTable(sq, 0.07, GraspTable.default_config(sq, max_seat_tilt=np.radians(5.0)))
    off = GraspTable(sq, 0.07)
    a = 0.6  # the start's face, turned and moved: top-down grasps are shared
    pose = np.array([0.45, -0.1, EXT[2] / 2, np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)])
    for t in (table, off):
        t.mask("start", bar.start_pose)
        t.mask("c", pose)
    shared = table.mask("start", bar.start_pose) & table.mask("c", pose)
    assert (shared & ~table.seated).any() and (shared & table.seated).any()
    rows_off, _ = off.top(["start", "c"], 10)
    assert np.array_equal(table.grasps.tcp, off.grasps.tcp) and off.seated.all()
    # the best-ranked grasps, marked unseated, are passed over for seated ones
    table.seated[:] = True
    table.seated[rows_off[:5]] = False
    rows, why = table.top(["start", "c"], 10)
    assert why is None and len(rows) > 0 and table.seated[rows].all()
    assert not set(rows) & set(rows_off[:5])
    # no seated grasp shared: the others are used (nothing solvable before is lost)
    table.seated[:] = False
    rows2, why2 = table.top(["start", "c"], 30)
    assert why2 is None and len(rows2) > 0


@pytest.mark.parametrize("bad", [-0.1, 4.0, float("nan")])
def test_bad_seat_tilt(bad):
    with pytest.raises(InvalidConfig, match="max_seat_tilt"):
        grasps.GraspConfig(max_seat_tilt=bad)
