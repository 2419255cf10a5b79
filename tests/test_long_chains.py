"""Issue 17 session 7: chains longer than max_depth through the graph of shared grasps
(search/long_chains.py), and the anytime solver's screen of placements the object does not stay
at (search/rest_screen.py)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from problem_files import box_problem_file

from mjx_reorient.search.long_chains import paths


def _line(n: int, width: int = 5):
    """Bases 0..n-1 in a line: start - 0 - 1 - .. - (n-1) - goal."""
    ns, ng = np.zeros(n, int), np.zeros(n, int)
    ns[0], ng[-1] = width, width
    share = np.zeros((n, n), int)
    for i in range(n - 1):
        share[i, i + 1] = share[i + 1, i] = width
    return ns, ng, share


def test_paths_of_exact_length():
    ns, ng, share = _line(4)
    assert paths(ns, ng, share, 4, 8) == [((0, 1, 2, 3), 5)]
    assert paths(ns, ng, share, 3, 8) == []  # no shorter chain, and a base is never reused
    assert paths(ns, ng, share, 5, 8) == []


def test_paths_widest_first_and_limited():
    # start - 0 - {1 (narrow), 2 (wide)} - 3 - goal: two chains of 3, the wide one first
    ns, ng = np.array([4, 0, 0, 0]), np.array([0, 0, 0, 6])
    share = np.zeros((4, 4), int)
    for a, b, w in ((0, 1, 1), (1, 3, 9), (0, 2, 7), (2, 3, 8)):
        share[a, b] = share[b, a] = w
    assert paths(ns, ng, share, 3, 8) == [((0, 2, 3), 4), ((0, 1, 3), 1)]
    assert paths(ns, ng, share, 3, 1) == [((0, 2, 3), 4)]
    assert paths(ns, ng, share, 2, 8) == []


def test_a_verdict_needs_more_than_long_depth():
    from mjx_reorient.errors import InvalidConfig
    from mjx_reorient.search.chains import PriorityConfig

    assert PriorityConfig().long_depth == 4
    with pytest.raises(InvalidConfig, match="long_depth"):
        PriorityConfig(long_depth=7)


def _box_problem(tmp_path):

    from mjx_reorient.world.problem import load_problem

    ext = (0.06, 0.04, 0.03)
    flat = [0.5, 0.0, ext[2] / 2, 1.0, 0.0, 0.0, 0.0]
    path = box_problem_file(tmp_path, ext, flat, [0.5, 0.2, *flat[2:]])
    t = math.radians(30.0)
    edge = [0.4, 0.1, ext[1] / 2 * math.sin(t) + ext[2] / 2 * math.cos(t),
            math.cos(t / 2), math.sin(t / 2), 0.0, 0.0]  # fmt: skip
    return load_problem(path), np.array([flat, edge, [0.3, -0.1, *flat[2:]]])


def test_rest_screen_rejects_a_placement_the_object_leaves(tmp_path, monkeypatch):
    from mjx_reorient.motion import at_rest
    from mjx_reorient.search import rest_screen
    from mjx_reorient.search.chains import OutOfTime

    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path / "cache"))
    problem, rows = _box_problem(tmp_path)
    calls = []
    real = at_rest.settle
    monkeypatch.setattr(rest_screen, "settle", lambda *a, **k: calls.append(1) or real(*a, **k))
    s = SimpleNamespace(problem=problem, book=SimpleNamespace(pose=lambda k: rows[k]),
                        deadline=float("inf"))  # fmt: skip
    assert rest_screen.unrest(s, (0,)) is None
    assert rest_screen.unrest(s, (0, 2)) is None
    assert rest_screen.unrest(s, (1,)) == 1  # the set-down into P_1 (segments pick, place, ..)
    assert rest_screen.unrest(s, (0, 1)) == 3  # the set-down into P_2
    assert len(calls) == 3  # one settle per candidate row
    s2 = SimpleNamespace(problem=problem, book=s.book, deadline=0.0)
    with pytest.raises(OutOfTime):
        rest_screen.unrest(s2, (0,))


def test_settle_is_one_run_per_resting_orientation(tmp_path, monkeypatch):
    """Yaw and x-y do not change the settle: a yawed copy is the cache's hit, its settled pose
    turned with it."""
    from mjx_reorient.geometry import matrix_to_quat, quat_to_matrix
    from mjx_reorient.motion import at_rest

    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path / "cache"))
    at_rest._MEMO.clear()
    problem, rows = _box_problem(tmp_path)
    first = at_rest.settle(problem.obj, rows[1], 0.0)
    rz = quat_to_matrix([math.cos(0.6), 0.0, 0.0, math.sin(0.6)])  # 1.2 rad about z
    yawed = np.concatenate(
        [[0.2, -0.3, rows[1][2]], matrix_to_quat(rz @ quat_to_matrix(rows[1][3:]))]
    )
    monkeypatch.setattr(at_rest, "_simulate", lambda *a: pytest.fail("simulated again"))
    again = at_rest.settle(problem.obj, yawed, 0.0)
    assert again.rot_drift == pytest.approx(first.rot_drift, abs=1e-6)
    assert again.pos_drift == pytest.approx(first.pos_drift, abs=1e-6)
    step = first.settled[:3] - rows[1][:3]
    assert np.allclose(again.settled[:3] - yawed[:3], rz @ step, atol=1e-6)


@pytest.mark.slow
def test_a_chain_of_four_poses_is_planned():
    """novel_dev2 n023_lumpy: the shortest chain of resting poses sharing grasps has 4 poses
    (before: chain_too_long); it is planned, passes check, and every placement is at rest."""
    from pathlib import Path

    from mjx_reorient.motion.at_rest import settle
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig
    from mjx_reorient.world.problem import load_problem

    root = Path(__file__).resolve().parents[1]
    problem = load_problem(root / "experiments/problems/novel_dev2/problems/n023_lumpy.json")
    plan = solve(problem, "anytime", SolverConfig(budget=20.0))
    assert plan.status == "solved", plan.reason
    assert len(plan.reorientation_poses) >= 3
    assert check_plan(plan, problem).ok
    for p in plan.reorientation_poses:
        assert settle(problem.obj, p, problem.table.height).at_rest()
