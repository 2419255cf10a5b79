"""Timed trajectories (motion/trajectory.py): limits at every sample, exact ends, continuity, the
path kept, untimeable plans refused; physics follows them; the CLI writes NPZ and CSV.

Plans come from the test-only IK builder in ``tests/plan_builders.py`` and from random waypoints.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).parent))
from plan_builders import box_problem, make_plan, pick_place_parts, pick_place_steps  # noqa: E402

from mjx_reorient.errors import InvalidConfig, InvalidPlan  # noqa: E402
from mjx_reorient.motion.costs import resample_path  # noqa: E402
from mjx_reorient.motion.plan import Step  # noqa: E402
from mjx_reorient.motion.trajectory import (  # noqa: E402
    CSV_COLUMNS,
    TrajectoryConfig,
    limit_ratios,
    load_trajectory,
    plan_duration,
    save_trajectory,
    time_plan,
    trajectory_mismatch,
)
from mjx_reorient.world import robot  # noqa: E402

LO, HI = robot.JOINT_LOWER, robot.JOINT_UPPER


def _random_steps(rng: np.random.Generator, n_moves: int = 3) -> tuple[np.ndarray, list[Step]]:
    """Random moves through the joint box (some resampled, i.e. collinear runs), with a grasp and
    a release between them."""
    q0 = LO + (HI - LO) * rng.uniform(0.2, 0.8, 7)
    steps, q = [], q0
    for m in range(n_moves):
        way = [q] + [LO + (HI - LO) * rng.uniform(0.05, 0.95, 7) for _ in range(rng.integers(1, 4))]
        path = np.array(way)
        if m % 2 == 0:
            path = resample_path(path, 0.05)
        steps.append(Step.move(path, holding=m % 2 == 1))
        steps.append(Step.grasp(0.04) if m % 2 == 0 else Step.release())
        q = path[-1]
    return q0, steps


def _check(traj, steps, q0, cfg: TrajectoryConfig) -> None:
    """Every property the module promises, on the samples themselves."""
    dt = 1.0 / cfg.rate
    vmax, amax, jmax = cfg.limits
    # the time grid
    assert np.allclose(traj.t, np.arange(len(traj.t)) * dt, atol=1e-12, rtol=0)
    # limits at every sample: positions, sampled velocities and accelerations, and the finite
    # differences of q, qd and qdd (mean velocity, acceleration and jerk between samples)
    assert np.all(traj.q >= LO) and np.all(traj.q <= HI)
    assert np.all(np.abs(traj.qd) <= vmax)
    assert np.all(np.abs(traj.qdd) <= amax)
    assert np.all(np.abs(np.diff(traj.q, axis=0)) / dt <= vmax * (1 + 1e-9))
    assert np.all(np.abs(np.diff(traj.qd, axis=0)) / dt <= amax * (1 + 1e-9))
    assert np.all(np.abs(np.diff(traj.qdd, axis=0)) / dt <= jmax * (1 + 1e-9))
    use = limit_ratios(traj)
    assert use["position"] == 0.0
    assert max(use["velocity"], use["acceleration"], use["jerk"]) <= 1.0
    # exact ends: the start, and each move's last waypoint bit for bit, at rest
    assert np.array_equal(traj.q[0], q0)
    assert np.all(traj.qd[0] == 0) and np.all(traj.qdd[0] == 0)
    for i, s in enumerate(steps):
        rows = traj.step_samples(i)
        if s.kind == "move" and s.holding and len(rows):  # a gentler carry
            h = cfg.holding_scale
            assert np.all(np.abs(traj.qd[rows]) <= vmax * h)
            assert np.all(np.abs(traj.qdd[rows]) <= amax * h)
            assert np.all(np.abs(np.diff(traj.qdd[rows], axis=0)) / dt <= jmax * h * (1 + 1e-9))
        if s.kind == "move" and len(rows):
            assert np.array_equal(traj.q[rows[-1]], s.q[-1])
            assert np.all(traj.qd[rows[-1]] == 0) and np.all(traj.qdd[rows[-1]] == 0)
        if s.kind != "move":  # the arm stands still, the gripper command is set
            assert np.all(traj.q[rows] == traj.q[rows[0] - 1])
            want = s.width if s.width is not None else robot.MAX_OPENING
            assert np.all(traj.gripper[rows] == want)
    assert np.array_equal(traj.q[-1], [s for s in steps if s.kind == "move"][-1].q[-1])
    # continuity of q and qd: no jumps (the finite differences above are bounded), and the
    # sampled derivatives are those of the samples (central differences, error O(jerk dt^2))
    vc = (traj.q[2:] - traj.q[:-2]) / (2 * dt)
    assert np.all(np.abs(vc - traj.qd[1:-1]) <= jmax * dt * dt + 1e-9)
    ac = (traj.qd[2:] - traj.qd[:-2]) / (2 * dt)
    assert np.all(np.abs(ac - traj.qdd[1:-1]) <= jmax * dt + 1e-9)
    # the path: every sample of a move lies on the polyline of its waypoints
    for i, s in enumerate(steps):
        if s.kind == "move" and len(s.q) > 1:
            assert _polyline_distance(traj.q[traj.step_samples(i)], s.q).max() < 1e-9
    assert trajectory_mismatch(traj, steps, q0) is None
    assert plan_duration(steps, q0, cfg) == pytest.approx(traj.duration, abs=1e-12)


def _polyline_distance(x: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance (M,) of each point of x (M, 7) from the polyline poly (N, 7)."""
    a, b = poly[:-1], poly[1:]
    d = b - a
    ll = np.maximum((d * d).sum(1), 1e-30)
    t = np.clip(((x[:, None] - a[None]) * d[None]).sum(-1) / ll, 0, 1)
    near = a[None] + t[..., None] * d[None]
    return np.linalg.norm(x[:, None] - near, axis=-1).min(axis=1)


@pytest.fixture(scope="module")
def box():
    problem = box_problem()
    plan = make_plan(problem, pick_place_steps(pick_place_parts(problem)))
    return plan, problem


def test_box_plan_is_timed_within_limits(box):
    plan, problem = box
    cfg = TrajectoryConfig()
    traj = time_plan(plan.steps, problem.robot_q, cfg)
    _check(traj, plan.steps, problem.robot_q, cfg)
    # a move reaches the limits somewhere (time-optimal), the gripper opens at the start
    use = limit_ratios(traj)
    assert use["jerk"] > 0.99
    assert traj.gripper[0] == robot.MAX_OPENING
    assert traj.step_kinds == tuple(s.kind for s in plan.steps)
    assert traj.step_durations().sum() == pytest.approx(traj.duration)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), rate=st.sampled_from([250.0, 500.0, 1000.0]))
def test_random_plans_within_limits(seed, rate):
    q0, steps = _random_steps(np.random.default_rng(seed))
    cfg = TrajectoryConfig(rate=rate)
    _check(time_plan(steps, q0, cfg), steps, q0, cfg)


def test_scaled_limits_are_kept_and_slower():
    q0, steps = _random_steps(np.random.default_rng(7))
    full = time_plan(steps, q0)
    cfg = TrajectoryConfig(
        velocity_scale=0.5, acceleration_scale=0.3, jerk_scale=0.2, holding_scale=0.25
    )
    slow = time_plan(steps, q0, cfg)
    _check(slow, steps, q0, cfg)
    assert slow.duration > full.duration


def test_collinear_waypoints_are_passed_without_stopping():
    q0 = robot.HOME_Q.copy()
    b = q0 + 0.6
    b[3] = -1.0
    line = np.linspace(q0, b, 25)  # one straight line, 25 waypoints
    bent = np.array([q0, (q0 + b) / 2 + 0.05, b])  # a corner: the arm must stop there
    t_line = time_plan([Step.move(line)], q0)
    t_bent = time_plan([Step.move(bent)], q0)
    speed = np.linalg.norm(t_line.qd, axis=1)
    assert (speed[1:-1] > 0).all()  # never at rest in between
    mid = np.argmin(np.linalg.norm(t_bent.q - bent[1], axis=1))
    assert np.linalg.norm(t_bent.q[mid] - bent[1]) == 0 and np.all(t_bent.qd[mid] == 0)


def test_waypoint_outside_limits_is_refused(box):
    plan, problem = box
    steps = list(plan.steps)
    q = steps[3].q.copy()
    q[len(q) // 2, 3] = robot.JOINT_UPPER[3] + 0.05  # joint4 above -0.0698
    steps[3] = Step.move(q, holding=True)
    with pytest.raises(InvalidPlan, match=r"steps\[3\] \(move\).*joint4.*outside its limits"):
        time_plan(steps, problem.robot_q)
    with pytest.raises(InvalidPlan):
        plan_duration(steps, problem.robot_q)
    # within the checker's slack it is clipped onto the limit, and the limits hold
    q[len(q) // 2, 3] = robot.JOINT_UPPER[3] + 5e-7
    steps[3] = Step.move(q, holding=True)
    assert time_plan(steps, problem.robot_q).q[:, 3].max() <= robot.JOINT_UPPER[3]


def test_discontinuous_move_is_refused(box):
    plan, problem = box
    with pytest.raises(InvalidPlan, match=r"steps\[0\].*from where the arm is"):
        time_plan(plan.steps, problem.robot_q + 0.01)


def test_config_validation():
    for kw in (
        {"rate": 0},
        {"rate": float("nan")},
        {"velocity_scale": 1.5},
        {"jerk_scale": 0},
        {"grasp_dwell": -1},
    ):
        with pytest.raises(InvalidConfig):
            TrajectoryConfig(**kw)


def test_save_and_load(box, tmp_path):
    plan, problem = box
    traj = time_plan(plan.steps, problem.robot_q, TrajectoryConfig(rate=500))
    npz, csv_path = save_trajectory(traj, tmp_path / "traj.npz")
    assert npz.name == "traj.npz" and csv_path.name == "traj.csv"
    back = load_trajectory(npz)
    for k in ("t", "segment", "q", "qd", "qdd", "gripper"):
        assert np.array_equal(getattr(back, k), getattr(traj, k))
    assert back.rate == 500 and back.step_kinds == traj.step_kinds and back.config == traj.config
    with open(csv_path) as f:
        rows = list(csv.reader(f))
    assert rows[0] == CSV_COLUMNS and len(rows) == len(traj.t) + 1
    last = np.array(rows[-1], float)
    assert last[0] == pytest.approx(traj.duration) and int(last[1]) == traj.segment[-1]
    assert np.allclose(last[2:9], traj.q[-1], atol=1e-8)
    with pytest.raises(InvalidPlan, match="not found"):
        load_trajectory(tmp_path / "missing.npz")


@pytest.mark.parametrize(
    "control,rate",
    [("pd", 500.0), pytest.param("position", 1000.0, marks=pytest.mark.slow)],
)
def test_execution_follows_the_trajectory(box, control, rate):
    from mjx_reorient.motion.execution import ExecConfig, execute_plan

    plan, problem = box
    traj = time_plan(plan.steps, problem.robot_q, TrajectoryConfig(rate=rate))
    res = execute_plan(plan, problem, ExecConfig(follow_control=control), trajectory=traj)
    assert res.success, (control, res.reason)
    assert res.sim_time == pytest.approx(traj.duration + 0.2 + 1.0, abs=0.01)  # + the settles
    assert res.max_tracking_err < 0.05
    # a trajectory of another plan is refused
    other = time_plan(plan.steps[:1], problem.robot_q)
    with pytest.raises(InvalidPlan, match="does not time this plan"):
        execute_plan(plan, problem, trajectory=other)


def test_cli_trajectory(box, tmp_path, capsys):
    from mjx_reorient.cli.main import main
    from mjx_reorient.motion.plan import save_plan

    plan, problem = box
    path = save_plan(plan, tmp_path / "p.json", problem)
    assert main(["trajectory", str(path), "--out", str(tmp_path / "tr"), "--rate", "500"]) == 0
    out = capsys.readouterr().out
    assert "duration" in out and (tmp_path / "tr.npz").is_file() and (tmp_path / "tr.csv").is_file()
    assert load_trajectory(tmp_path / "tr.npz").rate == 500
    # an untimeable plan: one error line, non-zero exit
    steps = list(plan.steps)
    q = steps[0].q.copy()
    q[-1, 0] = 3.5
    steps[0] = Step.move(q)
    bad = save_plan(make_plan(problem, steps), tmp_path / "bad.json", problem)
    assert main(["trajectory", str(bad), "--out", str(tmp_path / "bad")]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "outside its limits" in err, err
    # a bad scale: exit 2, one line
    assert main(["trajectory", str(path), "--out", str(tmp_path / "x"), "--jerk-scale", "2"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "jerk_scale" in err, err


def test_anytime_ranks_by_duration_when_asked(box):
    """The anytime solver's one score function: cost, or the timed trajectory's duration."""
    from types import SimpleNamespace

    from mjx_reorient.search.anytime import Search
    from mjx_reorient.search.chains import PriorityConfig

    plan, problem = box
    q0 = problem.robot_q
    fast = SimpleNamespace(steps=list(plan.steps), cost=200.0)
    steps = list(plan.steps)  # the same plan with a detour: slower, but given a lower cost
    detour = steps[0].q
    steps[0] = Step.move(np.concatenate([detour, detour[::-1][1:], detour[1:]]))
    slow = SimpleNamespace(steps=steps, cost=100.0)
    for objective, best in (("path_length", slow), ("duration", fast)):
        search = SimpleNamespace(
            config=SimpleNamespace(priority=PriorityConfig(objective=objective)),
            sq=SimpleNamespace(q_start=q0),
        )
        scores = {id(r): Search._score(search, r) for r in (fast, slow)}
        assert min(scores, key=scores.get) == id(best), objective
    assert Search._score(search, fast) == pytest.approx(time_plan(fast.steps, q0).duration)
    with pytest.raises(InvalidConfig, match="objective"):
        PriorityConfig(objective="speed")


def test_cli_objective_needs_anytime(box, tmp_path, capsys):
    from mjx_reorient.cli.main import main
    from mjx_reorient.world.problem import save_problem

    _, problem = box
    prob = save_problem(problem, tmp_path / "problem.json")
    args = ["solve", str(prob), "--solver", "es", "--objective", "duration", "--out"]
    assert main([*args, str(tmp_path / "p.json")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--solver anytime" in err, err


@pytest.mark.slow
def test_cli_execute_follows_a_trajectory_file(box, tmp_path, capsys):
    from mjx_reorient.cli.main import main
    from mjx_reorient.motion.plan import save_plan

    plan, problem = box
    path = save_plan(plan, tmp_path / "p.json", problem)
    assert main(["trajectory", str(path), "--out", str(tmp_path / "tr")]) == 0
    capsys.readouterr()
    assert main(["execute", str(path), "--trajectory", str(tmp_path / "tr.npz")]) == 0
    out = capsys.readouterr().out
    assert "duration" in out and "followed: trajectory" in out and "success" in out, out
    assert main(["execute", str(path), "--timed", "--rate", "500"]) == 0
