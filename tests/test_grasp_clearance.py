"""Tests of the vectorised object-frame grasp search (issue 16): the numpy hand-vs-object check
against MuJoCo's, Embree ray casts against the brute-force ones, the KD-tree pair suppression
against the greedy loop."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from mjx_reorient.motion import grasp_clearance as clearance
from mjx_reorient.motion import grasp_sampling as sampling
from mjx_reorient.motion import grasps
from mjx_reorient.motion.grasp_config import GraspConfig
from mjx_reorient.motion.hand import HandChecker, hand_boxes, hand_geometry
from mjx_reorient.world import library


def _pairs(obj, cfg, monkeypatch):
    """The contact pairs surface_candidates builds frames for (captured at the object check)."""
    got = {}
    real = sampling.object_clear

    def spy(o, c, mid, d, n_angles, shifts, width):
        got.update(mid=mid, d=d, n=n_angles, shifts=shifts, width=width)
        return real(o, c, mid, d, n_angles, shifts, width)

    monkeypatch.setattr(sampling, "object_clear", spy)
    sampling.surface_candidates(obj, cfg, hand_geometry().tip_reach)
    return got


@pytest.mark.parametrize("name", ["box_03", "mug_02", "lshape_01"])
def test_boxes_check_never_passes_a_hand_mujoco_finds_touching(name, monkeypatch):
    """Every candidate (pair x approach x depth): where MuJoCo's pose-by-pose check finds the
    hand touching the object, the numpy check does too; it keeps at least 80% of MuJoCo's
    free candidates (the rest: boxes that only an edge-edge axis would separate)."""
    obj = library.load_library_object(name)
    cfg = GraspConfig()
    p = _pairs(obj, cfg, monkeypatch)
    mid, d, a_n, shifts, width = p["mid"], p["d"], p["n"], p["shifts"], p["width"]
    free = sampling.object_clear(obj, cfg, mid, d, a_n, shifts, width)
    tip = hand_geometry().tip_reach
    angles = 2 * np.pi * np.arange(a_n) / a_n
    ones = np.ones(len(mid))
    tcp, *_ = sampling._frames(mid, d, ones, np.zeros((len(mid), 2, 3)), angles, shifts + tip, tip)
    checker = HandChecker(obj, None, cfg.hand_margin, cfg.object_margin)
    opening = np.repeat(width / 2 + cfg.clearance, a_n * len(shifts))
    rng = np.random.default_rng(0)
    rows = rng.choice(len(tcp), size=min(len(tcp), 3000), replace=False)
    mj = checker.approach_free(
        tcp[rows], opening[rows], cfg.approach_opening, cfg.pregrasp_distance, cfg.approach_steps
    )
    ours = free.reshape(-1)[rows]
    assert not np.any(ours & ~mj), f"{np.sum(ours & ~mj)} hands pass that MuJoCo finds touching"
    assert mj.sum() > 100
    assert ours.sum() >= 0.8 * mj.sum(), (ours.sum(), mj.sum())


def test_families_cover_every_checked_pose():
    """The swept boxes contain each box of every pose HandChecker.approach_free checks."""
    hb = hand_boxes()
    opening, wide = np.array([0.012, 0.03]), np.array([0.04, 0.04])
    fx, fy, fz = clearance.hand_families(hb, opening, wide, 0.05, 4, 0.0)
    for m in range(2):
        checks = [(0.0, f) for f in np.linspace(0, 1, 4)] + [(b, 1.0) for b in (0.05 / 3, 0.1 / 3)]
        for back, frac in checks:
            op = opening[m] + frac * (wide[m] - opening[m])
            for c, h, s in zip(hb.centre, hb.half, hb.slide[:, 1], strict=True):
                lo = c + np.array([0, s * op, -back]) - h
                hi = c + np.array([0, s * op, -back]) + h
                inside = (
                    (fx[:, 0] <= lo[0] + 1e-12)
                    & (fx[:, 1] >= hi[0] - 1e-12)
                    & (fy[:, m, 0] <= lo[1] + 1e-12)
                    & (fy[:, m, 1] >= hi[1] - 1e-12)
                    & (fz[:, 0] <= lo[2] + 1e-12)
                    & (fz[:, 1] >= hi[2] - 1e-12)
                )
                assert inside.any(), (m, back, frac, c)


def test_embree_hits_match_brute_force():
    """Widths and exit normals of rays through a mesh of two touching parts, Embree vs the
    brute-force Moller-Trumbore walk."""
    if not trimesh.ray.has_embree:
        pytest.skip("embreex is not installed")
    a = trimesh.creation.box((0.04, 0.04, 0.04))
    b = trimesh.creation.icosphere(subdivisions=3, radius=0.025)
    b.apply_translation([0.03, 0.0, 0.0])
    mesh = trimesh.util.concatenate([a, b])
    pts, face = trimesh.sample.sample_surface(mesh, 400, seed=3)
    dirs = -np.asarray(mesh.face_normals)[face]
    w1, n1 = sampling._surface_exits(mesh, np.asarray(pts), dirs)
    has = trimesh.ray.has_embree
    try:
        trimesh.ray.has_embree = False
        w0, n0 = sampling._surface_exits(mesh, np.asarray(pts), dirs)
    finally:
        trimesh.ray.has_embree = has
    agree = np.isclose(w0, w1, atol=1e-6)
    assert agree.mean() > 0.97, agree.mean()  # rays grazing an edge may differ
    both = agree & (w0 > 0)
    assert both.sum() > 100
    np.testing.assert_allclose(n0[both], n1[both], atol=1e-6)


def _nms_loop(mid, d, quality, distance, angle):
    order = np.argsort(-quality, kind="stable")
    kept: list[int] = []
    for i in order:
        if kept:
            k = np.asarray(kept)
            near = np.linalg.norm(mid[k] - mid[i], axis=1) < distance
            if near.any() and np.any(np.abs(d[k[near]] @ d[i]) > np.cos(angle)):
                continue
        kept.append(int(i))
    return np.asarray(kept, dtype=int)


def test_pair_suppression_matches_the_greedy_loop():
    rng = np.random.default_rng(5)
    mid = rng.uniform(-0.02, 0.02, size=(1500, 3))
    d = rng.normal(size=(1500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    quality = rng.uniform(0.5, 1.0, size=1500).round(2)  # ties too
    got = sampling.contact_pairs_nms(mid, d, quality, 0.004, 0.3)
    np.testing.assert_array_equal(got, _nms_loop(mid, d, quality, 0.004, 0.3))
    assert 100 < len(got) < 1500


def test_mujoco_check_still_available():
    """object_check='mujoco' (the check before issue 16) keeps a superset of 'boxes'."""
    obj = library.load_library_object("box_01")
    grasps._OBJECT_CACHE.clear()
    ours = grasps.AntipodalGraspPlanner(GraspConfig()).object_grasps(obj)
    mj = grasps.AntipodalGraspPlanner(GraspConfig(object_check="mujoco")).object_grasps(obj)
    key = lambda g: {tuple(np.round(t[:3].ravel(), 7)) for t in g.tcp}  # noqa: E731
    assert key(ours) <= key(mj)
    assert len(ours) >= 0.8 * len(mj)
