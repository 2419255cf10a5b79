"""The hold factor of grasps (issue 17 item 5): friction margin, contact patch, gravity torque."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh
from problem_files import FLAT, box_problem_file

from mjx_reorient.motion import grasp_hold, grasps
from mjx_reorient.motion.grasp_config import GraspConfig
from mjx_reorient.motion.grasp_table import GraspTable
from mjx_reorient.motion.sequence import Sequencer
from mjx_reorient.world import library, objects
from mjx_reorient.world.problem import load_problem

DOWN = np.array([[0.0, 0.0, -1.0]])  # gravity in the object frame of an unrotated object


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hold")
    out = {}
    for name, ext in (("box", (0.05, 0.05, 0.05)), ("bar", (0.30, 0.04, 0.04))):
        trimesh.creation.box(extents=ext).export(tmp / f"{name}.stl")
        out[name] = objects.load_mesh_object(str(tmp / f"{name}.stl"), decomposition=None)
    return out


def _hold(obj, cfg, grasp_set, gravity=DOWN):
    arms = grasp_hold.torque_arms(obj, grasp_set.tcp, grasp_set.contacts)
    torque = grasp_hold.torque_factor(arms, grasp_hold.lever_scale(obj, cfg), gravity)
    return grasp_set.hold * torque


ON = GraspConfig(hold_weight=1.0)


def test_com_grasp_of_a_box_holds_better_than_the_end_of_a_long_bar(meshes):
    cfg = ON
    box, bar = meshes["box"], meshes["bar"]
    gb, gr = grasps.object_grasps(box, cfg), grasps.object_grasps(bar, cfg)
    # across the box through its centre, closing along y (horizontal)
    mid_b = gb.contacts.mean(axis=1)
    y_b = np.abs(gb.tcp[:, :3, 1] @ [0, 1, 0])
    i = int(np.argmin(np.linalg.norm(mid_b - box.com, axis=1) + (y_b < 0.99)))
    # across the bar near one end (x = 0.13 of a 0.15 half length), closing along y
    mid_r = gr.contacts.mean(axis=1)
    y_r = np.abs(gr.tcp[:, :3, 1] @ [0, 1, 0])
    j = int(np.argmin(np.abs(mid_r[:, 0] - 0.13) + np.abs(mid_r[:, 2]) + (y_r < 0.99)))
    assert np.linalg.norm(mid_b[i] - box.com) < 0.01 and abs(mid_r[j, 0] - 0.13) < 0.01
    hb, hr = _hold(box, cfg, gb.take([i])), _hold(bar, cfg, gr.take([j]))
    assert hb[0] > 0.5 > 0.2 > hr[0]
    # the bar's own grasp through its centre holds far better than the one at the end
    k = int(np.argmin(np.abs(mid_r[:, 0]) + np.abs(mid_r[:, 2]) + (y_r < 0.99)))
    assert _hold(bar, cfg, gr.take([k]))[0] > 4 * hr[0]
    # held at the end with the bar standing on that end, gravity pulls along the lever: no torque
    up = grasp_hold.torque_factor(
        grasp_hold.torque_arms(bar, gr.tcp[[j]], gr.contacts[[j]]),
        grasp_hold.lever_scale(bar, cfg),
        np.array([[-1.0, 0.0, 0.0]]),
    )
    assert up[0] > 0.95


def test_a_face_contact_holds_better_than_an_edge_or_a_slanted_one(meshes):
    box, cfg = meshes["box"], ON
    h = 0.025
    face = [[-h, 0.0, 0.0], [h, 0.0, 0.0]]
    corner = [[-h, h - 0.002, h - 0.002], [h, h - 0.002, h - 0.002]]  # a pad quarter on the face
    slant = [[-h, -0.012, 0.0], [h, 0.012, 0.0]]  # 25.6 deg off the normals (cone: 45 deg)
    got = grasp_hold.static_hold(box, cfg, np.array([face, corner, slant]))
    assert got[0] > 0.95
    assert got[1] < 0.8 * got[0]
    assert 0.3 < got[2] < 0.7
    # without the patch term the corner pair holds like the face pair
    flat = grasp_hold.static_hold(box, replace(cfg, hold_patch_weight=0.0), np.array([corner]))
    assert flat[0] > 0.95


def test_the_hold_is_finite_and_in_range_for_library_objects():
    cfg = ON
    gravity = grasp_hold.carry_gravity([[1, 0, 0, 0], [0, 1, 0, 0], [0.7071, 0, 0.7071, 0]])
    assert np.allclose(np.linalg.norm(gravity, axis=1), 1.0)
    for name in library.library_names()[::15]:
        obj = library.load_library_object(name)
        g = grasps.object_grasps(obj, cfg)
        assert g.hold is not None and g.hold.shape == (len(g),), name
        assert np.all(np.isfinite(g.hold)) and np.all((g.hold > 0) & (g.hold <= 1)), name
        h = _hold(obj, cfg, g, gravity)
        assert np.all(np.isfinite(h)) and np.all((h > 0) & (h <= 1)), name
        assert h.std() > 0.01, name  # it tells grasps apart


def test_off_keeps_the_grasps_and_the_old_ranking(tmp_path):
    ext = (0.12, 0.04, 0.03)
    start = [0.5, 0.1, ext[2] / 2, *FLAT]
    goal = [0.5, -0.15, ext[2] / 2, 0.0, 1.0, 0.0, 0.0]
    problem = load_problem(box_problem_file(tmp_path, ext, start, goal, mesh="bar", scale=1.0))
    sq = Sequencer(problem)
    on = GraspTable(sq, 0.07, GraspTable.default_config(sq, hold_weight=1.0))
    off = GraspTable(sq, 0.07)
    assert off.config.hold_weight == 0.0  # off by default (BENCHMARKS.md, issue 17 item 5)
    # the same grasps, in the same order; off computes no hold
    assert np.array_equal(on.grasps.tcp, off.grasps.tcp)
    assert np.array_equal(on.grasps.quality, off.grasps.quality)
    assert np.all(off.grasps.hold == 1.0) and not np.all(on.grasps.hold == 1.0)
    a = 0.6  # the start's face, turned and moved: top-down grasps are shared
    pose = np.array([0.45, -0.1, ext[2] / 2, np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)])
    for t in (on, off):
        t.mask("start", problem.start_pose)
        t.mask("c", pose)
    rows_off, _ = off.top(["start", "c"], 6)
    # the ranking before item 5: quality x the per-pose factors, nothing else
    e = [off._masks["start"], off._masks["c"]]
    base = np.maximum(off.grasps.quality, 1e-12)
    rank = base * (e[0][1] / base) * (e[1][1] / base)
    ref = off.filter.select(e[0][2], e[0][0] & e[1][0], rank, 6, poses=(e[1][2],))
    assert rows_off == [int(g) for g in ref] and len(rows_off) > 0
    assert np.all(off.hold([problem.start_pose, pose]) == 1.0)
    # on: the same rank times the hold; grasps near the bar's ends drop down the order
    h = on.hold([problem.start_pose, pose])
    both = np.flatnonzero(e[0][0] & e[1][0])
    assert h[both].std() > 0.01
    lever = np.linalg.norm(on.grasps.contacts.mean(axis=1) - problem.obj.com, axis=1)
    near, far = both[lever[both] < 0.01], both[lever[both] > 0.04]
    assert near.size and far.size and np.median(h[near]) > np.median(h[far])
    keep0 = GraspTable(sq, 0.07, GraspTable.default_config(sq, hold_weight=1.0, hold_keep=0.0))
    for t in (keep0,):
        t.mask("start", problem.start_pose)
        t.mask("c", pose)
    rows_all, _ = keep0.top(["start", "c"], 6)
    rows_on, _ = on.top(["start", "c"], 6)
    assert len(rows_all) == 6 and 0 < len(rows_on) <= 6
    assert rows_on == [g for g in rows_all if h[g] >= 0.5 * h[rows_all].max()]  # hold_keep
    assert np.mean(lever[rows_all]) <= np.mean(lever[rows_off]) + 1e-9
    # hold_enough: grasps holding at least that well rank alike (the old ranking among them)
    capped = GraspTable(sq, 0.07, GraspTable.default_config(sq, hold_weight=1.0, hold_enough=0.5))
    hc = capped.hold([problem.start_pose, pose])
    assert np.allclose(hc, np.minimum(h / 0.5, 1.0)) and (h >= 0.5).any() and (h < 0.5).any()
