"""Issue 17 session 7: a held transit whose start is inside the planner's padding (an object
resting beside a box taller than the lift) is planned after a longer straight lift, and the
retreats fall back to straight up (motion/clear_moves.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from problem_files import FLAT, box_clutter, box_problem_file, solve_anytime

EXT = (0.10, 0.05, 0.022)  # the slab [m]


def _beside_tall_box(folder: Path, gap: float = 0.001) -> Path:
    """A slab moved 0.3 m across the table; at the start its +x end is ``gap`` from a box
    12 cm tall (the lift is 8 cm)."""
    start = [0.50, -0.15, EXT[2] / 2]
    half = [0.03, 0.04, 0.06]
    box = box_clutter(half, [start[0] + EXT[0] / 2 + gap + half[0], start[1], half[2], *FLAT])
    goal = [0.50, 0.15, EXT[2] / 2, *FLAT]
    return box_problem_file(folder, EXT, [*start, *FLAT], goal, [box], "beside_box", "slab")


def test_lift_beside_a_tall_box_is_extended(tmp_path, monkeypatch):
    from mjx_reorient.motion import sequence
    from mjx_reorient.motion.check import check_plan

    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path / "cache"))
    path = _beside_tall_box(tmp_path)
    # the vertical lift alone (session 9's held clearance, on by default, lifts away from the
    # box instead: tests/test_held_clearance.py)
    problem, plan = solve_anytime(path, 20.0, held_clearance=0.0)
    assert plan.status == "solved", plan.reason
    report = check_plan(plan, problem)
    assert report.ok, report.errors[:3]
    # the carry starts with a straight lift higher than lift_height (8 cm): past the box
    carry = next(s for s in plan.steps if s.kind == "move" and s.holding)
    from mjx_reorient.motion.ik import tcp_pose
    from mjx_reorient.world.scene import Scene

    scene = Scene(problem)
    z = [tcp_pose(scene, q)[2, 3] for q in carry.q]
    assert max(z) - z[0] > 0.08
    # without the extension every held transit starts in the padding of the box: no plan
    monkeypatch.setattr(sequence, "clear_transit_ends", lambda seq, q, t, lift, tp, dn: (lift, dn))
    _, before = solve_anytime(path, 8.0, held_clearance=0.0)
    assert before.status == "no_solution"
    assert "transit while holding failed" in before.reason


def test_retreat_falls_back_to_straight_up(monkeypatch):
    """When the approach-axis retreat failed: straight up first, then back and up at 45 deg,
    each ``retreat_distance`` long; None when both are blocked too."""
    import numpy as np

    from mjx_reorient.motion import clear_moves

    t = np.eye(4)
    t[:3, :3] = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]  # approach axis +x
    t[:3, 3] = [0.5, 0.0, 0.1]
    monkeypatch.setattr(clear_moves, "tcp_pose", lambda scene, q: t)
    tried = []

    def straight(q, to, free=()):
        tried.append(to[:3, 3] - t[:3, 3])
        return np.zeros((2, 7)) if len(tried) in free else None

    class Seq:
        config = type("C", (), {"retreat_distance": 0.08})()
        scene = None

    seq = Seq()
    seq._straight = lambda q, to: straight(q, to, free=(1,))
    assert clear_moves.clear_retreat(seq, np.zeros(7)) is not None
    assert np.allclose(tried, [[0.0, 0.0, 0.08]])
    tried.clear()
    seq._straight = lambda q, to: straight(q, to, free=(2,))
    assert clear_moves.clear_retreat(seq, np.zeros(7)) is not None
    d = 0.08 / np.sqrt(2.0)
    assert np.allclose(tried, [[0.0, 0.0, 0.08], [-d, 0.0, d]])
    tried.clear()
    seq._straight = lambda q, to: straight(q, to)
    assert clear_moves.clear_retreat(seq, np.zeros(7)) is None and len(tried) == 2


@pytest.mark.slow
def test_dev2_split_slab_beside_a_box_is_solved():
    """Seed 50,099 of the dev2 split (out of novel_dev2's 46): the slab rests 0.6 mm from a
    10.3 cm box; before, 33 chains failed 'transit while holding' in 10 s."""
    from mjx_reorient.motion.check import check_plan

    root = Path(__file__).resolve().parent / "data/issue17_s7/problems/n099_slab.json"
    problem, plan = solve_anytime(root, 10.0)
    assert plan.status == "solved", plan.reason
    assert check_plan(plan, problem).ok
