"""Issue 17: poses the object does not rest at in MuJoCo (motion/at_rest.py, search/rest_verdict.py).

A box on a face stays; a box released on an edge topples onto a face (tens of degrees). A goal
it does not stay at is refused at once with ``goal_not_at_rest``; a start it does not stay at is
planned from and warned about."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from problem_files import box_problem_file

EXT = (0.06, 0.04, 0.03)  # the box [m]


def _on_edge(x: float, y: float, tilt_deg: float) -> list[float]:
    """The box tilted about x by ``tilt_deg``, its lowest edge on the table (z = 0)."""
    t = math.radians(tilt_deg)
    z = EXT[1] / 2 * math.sin(t) + EXT[2] / 2 * math.cos(t)
    return [x, y, z, math.cos(t / 2), math.sin(t / 2), 0.0, 0.0]


def _flat(x: float, y: float) -> list[float]:
    return [x, y, EXT[2] / 2, 1.0, 0.0, 0.0, 0.0]


def _problem(folder: Path, start, goal):
    from mjx_reorient.world.problem import load_problem

    return load_problem(box_problem_file(folder, EXT, start, goal))


def test_settle_face_stays_edge_topples(tmp_path, monkeypatch):
    from mjx_reorient.motion.at_rest import settle

    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path / "cache"))
    p = _problem(tmp_path, _flat(0.5, -0.1), _on_edge(0.5, 0.1, 30.0))
    flat = settle(p.obj, p.start_pose, p.table.height)
    assert flat.still and flat.at_rest()
    assert flat.pos_drift < 5e-4 and flat.rot_drift < math.radians(0.5)
    edge = settle(p.obj, p.goal_pose, p.table.height)
    assert not edge.at_rest()
    assert math.radians(20.0) < edge.rot_drift < math.radians(40.0)  # onto the face below
    assert abs(edge.settled[2] - EXT[2] / 2) < 1e-3  # it lies flat now, wherever it slid
    # where on the table does not matter; the settled pose is reported under the pose given
    moved = settle(p.obj, _on_edge(0.3, 0.2, 30.0), p.table.height)
    assert abs(moved.rot_drift - edge.rot_drift) < 1e-6
    assert np.allclose(moved.settled[:2] - [0.3, 0.2], edge.settled[:2] - [0.5, 0.1], atol=1e-6)


def test_settle_is_cached_by_mesh_and_pose(tmp_path, monkeypatch):
    from mjx_reorient.motion import at_rest

    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path / "cache"))
    p = _problem(tmp_path, _flat(0.5, -0.1), _on_edge(0.5, 0.1, 30.0))
    at_rest._MEMO.clear()  # the memo is keyed by content: an earlier test's box would hit
    first = at_rest.settle(p.obj, p.goal_pose, p.table.height)
    files = list((tmp_path / "cache" / "rest").glob("*.npz"))
    assert len(files) == 1
    at_rest._MEMO.clear()

    def boom(*a, **k):
        raise AssertionError("simulated again despite the cache")

    monkeypatch.setattr(at_rest, "_simulate", boom)
    again = at_rest.settle(p.obj, p.goal_pose, p.table.height)  # from the disk entry
    assert np.array_equal(again.settled, first.settled)
    with pytest.raises(AssertionError, match="simulated again"):  # another pose: a miss
        at_rest.settle(p.obj, _on_edge(0.5, 0.1, 25.0), p.table.height)


def test_goal_not_at_rest_is_refused(tmp_path, monkeypatch):
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig
    from mjx_reorient.search.verdicts import VERDICTS

    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path / "cache"))
    p = _problem(tmp_path, _flat(0.5, -0.15), _on_edge(0.5, 0.15, 30.0))
    plan = solve(p, "anytime", SolverConfig(budget=10.0), model="none")
    assert plan.status == "no_solution"
    assert plan.stats["verdict"] == "goal_not_at_rest" in VERDICTS
    assert plan.reason.startswith("goal_not_at_rest: ") and "deg" in plan.reason
    assert plan.stats["rest"]["goal"]["rot_drift_deg"] > 20.0
    assert plan.solver == "anytime" and plan.time_s < 2.0  # refused before any planning
    # without the check the solver plans (and its verdict, if any, is another)
    off = solve(p, "es", SolverConfig(budget=3.0, rest_check=False))
    assert off.stats.get("verdict") != "goal_not_at_rest"
    assert "rest" not in off.stats


def test_start_not_at_rest_is_planned_with_a_warning(tmp_path, monkeypatch):
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig

    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path / "cache"))
    p = _problem(tmp_path, _on_edge(0.5, -0.15, 30.0), _flat(0.5, 0.15))
    seen = []
    plan = solve(p, "anytime", SolverConfig(budget=15.0), model="none", on_improvement=seen.append)
    assert plan.stats.get("verdict") != "goal_not_at_rest"
    warns = plan.stats["warnings"]
    assert len(warns) == 1 and warns[0].startswith("the start pose is not at rest"), warns
    assert plan.stats["rest"]["start"]["rot_drift_deg"] > 20.0
    assert plan.stats["rest"]["goal"]["rot_drift_deg"] < 0.5
    assert plan.status == "solved", plan.reason
    assert check_plan(plan, p).ok
    # the times count the check: the first plan handed out and the final one agree
    assert seen and seen[0].first_solution_s == pytest.approx(plan.first_solution_s)
    assert plan.anytime[0, 0] == pytest.approx(plan.first_solution_s)
    assert plan.first_solution_s > plan.stats["rest_check_s"] > 0.0


def test_resting_ends_have_no_warning(tmp_path, monkeypatch):
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig

    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path / "cache"))
    p = _problem(tmp_path, _flat(0.5, -0.15), _flat(0.5, 0.15))
    plan = solve(p, "anytime", SolverConfig(budget=10.0), model="none")
    assert plan.status == "solved", plan.reason
    assert "warnings" not in plan.stats
    assert plan.stats["rest"]["start"]["pos_drift_mm"] < 0.5
    assert plan.stats["rest_check_s"] > 0.0
