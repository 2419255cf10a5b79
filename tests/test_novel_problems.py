"""experiments/novel_problems.py: deterministic problem sets of new meshes, hand-free grasps at
both ends, disjoint dev and test seeds."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import novel_problems as nv  # noqa: E402

from mjx_reorient.motion.grasp_filter import PoseFilter  # noqa: E402
from mjx_reorient.motion.problems import GraspableConfig  # noqa: E402
from mjx_reorient.world.problem import load_problem  # noqa: E402

SETS = ROOT / "experiments" / "problems"


def test_splits_disjoint():
    dev = {nv.problem_seed("dev", i) for i in (0, nv.MAX_N - 1)}
    dev2 = {nv.problem_seed("dev2", i) for i in (0, nv.MAX_N - 1)}
    test = {nv.problem_seed("test", i) for i in (0, nv.MAX_N - 1)}
    assert max(dev) < min(dev2) and max(dev2) < min(test)
    with pytest.raises(ValueError):
        nv.problem_seed("dev", nv.MAX_N)
    with pytest.raises(ValueError):
        nv.problem_seed("train", 0)


def test_generate_deterministic_and_graspable(tmp_path, monkeypatch):
    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path / "cache"))
    fams = ("tall", "plate")  # convex: loading needs no CoACD
    rows = nv.generate("dev", 2, tmp_path / "a", fams)
    assert [r["family"] for r in rows] == ["tall", "plate"]
    again = nv.generate("dev", 2, tmp_path / "b", fams)
    assert again == rows
    for sub in ("problems", "meshes"):
        a = sorted((tmp_path / "a" / sub).iterdir())
        b = sorted((tmp_path / "b" / sub).iterdir())
        assert [p.name for p in a] == [p.name for p in b]
        assert all(x.read_bytes() == y.read_bytes() for x, y in zip(a, b, strict=True))
    for row in rows:
        problem = load_problem(tmp_path / "a" / row["file"])
        assert "mesh" in problem.object_source and len(problem.clutter) >= 5
        assert row["seed"] >= nv.SPLITS["dev"] and row["faces"] > 0
        pf = PoseFilter(problem, config=GraspableConfig().grasp)
        assert nv.free_grasps(pf, problem.start_pose) >= 1
        assert nv.free_grasps(pf, problem.goal_pose) >= 1


def test_committed_sets():
    seeds = {}
    for split in ("dev", "dev2", "test"):
        index = json.loads((SETS / f"novel_{split}" / "index.json").read_text())
        assert index["split"] == split
        rows = index["problems"]
        assert len(rows) >= 40
        for r in rows:
            assert (SETS / f"novel_{split}" / r["file"]).is_file()
            assert (SETS / f"novel_{split}" / r["mesh"]).is_file()
            assert r["free_grasps_start"] >= 1 and r["free_grasps_goal"] >= 1
            assert r["clutter"] >= 5
        seeds[split] = {r["seed"] for r in rows}
        assert np.mean([r["reorient"] for r in rows]) > 0.6
    assert not seeds["dev"] & seeds["test"] and not seeds["dev2"] & (seeds["dev"] | seeds["test"])
