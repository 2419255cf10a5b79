"""Issue 17 item 5, session 9: the straight lift and set-down keep the held object clear of the
clutter (motion/held_clearance.py): an object resting 1 mm beside a box leaves it moving away."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from problem_files import solve_anytime

EXT = (0.10, 0.05, 0.022)  # the slab [m]


def _beside_box(folder: Path, gap: float, height: float) -> Path:
    """A slab moved 0.3 m across the table; at the start its +x end is ``gap`` from a box."""
    import trimesh

    trimesh.creation.box(extents=EXT).export(folder / "slab.stl")
    start = [0.50, -0.15, EXT[2] / 2]
    half = [0.03, 0.04, height / 2]
    data = {
        "format": "mjx_reorient.problem/1",
        "object": {"mesh": "slab.stl"},
        "start_pose": [*start, 1.0, 0.0, 0.0, 0.0],
        "goal_pose": [0.50, 0.15, EXT[2] / 2, 1.0, 0.0, 0.0, 0.0],
        "clutter": [
            {"box": half, "pose": [start[0] + EXT[0] / 2 + gap + half[0], start[1], half[2],
                                   1.0, 0.0, 0.0, 0.0]}
        ],
    }  # fmt: skip
    path = folder / "beside_box.json"
    path.write_text(json.dumps(data))
    return path


def _lift(problem, plan):
    """The first carry's lift (its waypoints up to 8 cm of rise), the grasp's t_tcp_obj and
    width, and the object's planned x along the lift."""
    from mjx_reorient.geometry import invert, pose_to_matrix
    from mjx_reorient.motion.ik import tcp_pose
    from mjx_reorient.world.scene import Scene

    scene = Scene(problem)
    i = next(k for k, s in enumerate(plan.steps) if s.kind == "move" and s.holding)
    carry, grasp = plan.steps[i], plan.steps[i - 1]
    t_rel = invert(tcp_pose(scene, carry.q[0])) @ pose_to_matrix(problem.start_pose)
    ts = [tcp_pose(scene, q) @ t_rel for q in carry.q]
    rise = np.array([t[2, 3] - ts[0][2, 3] for t in ts])
    n = 1 + int(np.argmax(rise > 0.075))  # the lift: the prefix up to its top (8 cm)
    return carry.q[:n], t_rel, grasp.width, np.array([t[0, 3] for t in ts[:n]])


def test_lift_beside_a_box_moves_away(tmp_path, monkeypatch):
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.motion.collision import CollisionChecker
    from mjx_reorient.motion.held_clearance import held_clutter_profile, lift_is_clear
    from mjx_reorient.world.scene import Scene

    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path / "cache"))
    path = _beside_box(tmp_path, gap=0.001, height=0.06)
    problem, plan = solve_anytime(path, 4.0)
    assert plan.status == "solved", plan.reason
    assert check_plan(plan, problem).ok
    lift, t_rel, width, xs = _lift(problem, plan)
    assert xs[-1] - xs[0] < -0.02  # the lift runs away from the box (it is at +x)
    checker = CollisionChecker(Scene(problem))
    checker.set_attached(t_rel, width, allow_table_contact=True)
    assert lift_is_clear(checker, lift, 0.003)
    dist, _, away = held_clutter_profile(checker, lift[:1], 0.003)
    assert 0.0005 < dist[0] < 0.0015 and away is not None and away[0] < -0.99
    # the old plan: the lift straight up, 1 mm from the box all the way (the rule refuses it)
    problem, old = solve_anytime(path, 4.0, held_clearance=0.0)
    assert old.status == "solved" and check_plan(old, problem).ok
    lift, t_rel, width, xs = _lift(problem, old)
    assert abs(xs[-1] - xs[0]) < 1e-3
    checker = CollisionChecker(Scene(problem))
    checker.set_attached(t_rel, width, allow_table_contact=True)
    assert not lift_is_clear(checker, lift, 0.003)


def test_given_poses_keep_their_lift_chosen_ones_are_refused(monkeypatch):
    """Where no piece keeps the clearance, the problem's start or goal keeps its vertical piece
    and a placement the planner chose gets None."""
    from mjx_reorient.motion import held_clearance

    vertical = np.zeros((3, 7))

    class Seq:
        config = type("C", (), {"lift_height": 0.08, "held_clearance": 0.003})()
        checker = None
        _state = ()
        _clear_cache: dict = {}

        def _straight(self, q, to):
            return vertical

    monkeypatch.setattr(held_clearance, "lift_is_clear", lambda checker, path, c: False)
    monkeypatch.setattr(
        held_clearance, "held_clutter_profile", lambda ch, qs, c: (None, None, np.array([1, 0, 0]))
    )
    seq = Seq()
    assert held_clearance.clear_lift(seq, np.zeros(7), np.eye(4), given_pose=True) is vertical
    assert held_clearance.clear_lift(seq, np.zeros(7), np.eye(4), given_pose=False) is None
    seq.config.held_clearance = 0.0  # off: the vertical piece, unchecked
    assert held_clearance.clear_lift(seq, np.zeros(7), np.eye(4), given_pose=False) is vertical
