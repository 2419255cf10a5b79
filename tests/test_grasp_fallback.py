"""The wider grasp set tried after a ``no_chain`` verdict (search/grasp_fallback.py, issue 17
session 8)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from mjx_reorient import deadline
from mjx_reorient.motion.grasp_config import GraspConfig
from mjx_reorient.motion.plan import Plan
from mjx_reorient.search import grasp_fallback
from mjx_reorient.search.solvers import SolverConfig

POSE = [0.5, 0.0, 0.02, 1.0, 0.0, 0.0, 0.0]


ROOT = Path(__file__).resolve().parents[1]


def _plan(status="no_solution", verdict="no_chain", extra=None, **kw):
    stats = {"verdict": verdict, "verdict_detail": "no chain ... impossible for this hand"}
    if status == "solved":
        stats = {}
    stats.update(extra or {})
    return Plan(status=status, start_pose=POSE, goal_pose=POSE, reason=f"{verdict}: x",
                stats=stats, **kw)  # fmt: skip


def test_fallback_settings_are_the_defaults_with_more_depths_and_a_lower_threshold():
    cfg = SolverConfig()
    wide = grasp_fallback.fallback_grasps(cfg)
    default = GraspConfig()
    assert set(default.finger_depths) < set(wide.finger_depths)
    assert len(wide.finger_depths) == 8
    assert wide.alpha == pytest.approx(0.3)
    assert wide.max_approach_up == default.max_approach_up
    seq = cfg.sequence
    assert wide.pregrasp_distance == max(seq.approach_distance, seq.retreat_distance)
    # the grasp table's own defaults for a table built without a config
    assert wide.hand_margin == pytest.approx(0.005)


def test_no_chain_runs_again_with_the_wider_set_and_its_plan_is_returned():
    calls = []

    def run(config, cb):
        calls.append(config)
        return _plan("solved", first_solution_s=1.0, time_s=1.5, anytime=[[1.0, 3.0]])

    cfg = SolverConfig(budget=10.0)
    t0 = __import__("time").perf_counter() - 2.0  # the first run took 2 s
    out = grasp_fallback.retry(_plan(), run, cfg, t0)
    assert len(calls) == 1
    assert calls[0].grasps == grasp_fallback.fallback_grasps(cfg)
    assert 7.5 < calls[0].budget < 8.0  # what is left of the budget
    assert out.status == "solved"
    assert out.first_solution_s == pytest.approx(3.0, abs=0.2)  # counted from the first start
    assert out.time_s == pytest.approx(3.5, abs=0.2)
    assert np.allclose(out.anytime[:, 1], [3.0])
    assert out.stats["grasp_fallback"]["first_verdict"] == "no_chain"


def test_other_outcomes_and_the_switch_off_leave_the_plan_alone():
    def run(config, cb):
        pytest.fail("the fallback ran")

    cfg = SolverConfig(budget=10.0)
    t0 = __import__("time").perf_counter()
    for plan in (
        _plan("solved"),
        _plan(verdict="budget_exhausted"),
        _plan(verdict="chain_too_long"),
    ):
        assert grasp_fallback.retry(plan, run, cfg, t0) is plan
    first = _plan()
    off = SolverConfig(budget=10.0, grasp_fallback=False)
    assert grasp_fallback.retry(first, run, off, t0) is first
    # already the wider set: nothing wider to try
    wide = SolverConfig(budget=10.0, grasps=grasp_fallback.fallback_grasps(cfg))
    assert grasp_fallback.retry(first, run, wide, t0) is first


def test_verdict_names_the_wider_set_or_that_it_was_not_tried():
    cfg = SolverConfig(budget=10.0)
    t0 = __import__("time").perf_counter()
    out = grasp_fallback.retry(_plan(), lambda c, cb: _plan(), cfg, t0)
    assert out.stats["verdict"] == "no_chain"
    assert "also with the wider fallback grasp set" in out.stats["verdict_detail"]
    assert out.reason.startswith("no_chain: ")
    late = grasp_fallback.retry(_plan(), lambda c, cb: pytest.fail("ran"), cfg, t0 - 9.8)
    assert late.stats["grasp_fallback"]["tried"] is False
    assert "not tried" in late.stats["verdict_detail"]
    # a chain found by the wider set but no plan in time is no longer called impossible
    found = _plan(verdict="budget_exhausted", extra={"candidates_s": 0.4}, time_s=3.0)
    out = grasp_fallback.retry(_plan(), lambda c, cb: found, cfg, t0)
    assert out.stats["verdict"] == "budget_exhausted"
    # the budget ended before the wider set's candidates: the first proof, said to be cut short
    cut = _plan(verdict="budget_exhausted", time_s=3.0)
    out = grasp_fallback.retry(_plan(), lambda c, cb: cut, cfg, t0)
    assert out.stats["verdict"] == "no_chain"
    assert "cut short by the budget" in out.stats["verdict_detail"]
    assert out.reason.startswith("no_chain: ")


def test_the_second_run_stops_at_the_first_runs_deadline():
    """Work behind a fixed interface (the grasp search) checks the deadline the fallback sets
    around the second run: a run that would go on for 5 s ends with the budget (1 s, of which
    0.3 s were the first run's), and the first run's verdict says the wider set was cut."""
    calls = []

    def run(config, cb):  # a long grasp search, checking between its units of work
        calls.append(config.budget)
        end = time.perf_counter() + 5.0
        while time.perf_counter() < end:
            deadline.check()
            time.sleep(0.005)
        return _plan()

    cfg = SolverConfig(budget=1.0)
    t0 = time.perf_counter() - 0.3
    out = grasp_fallback.retry(_plan(), run, cfg, t0)
    wall = time.perf_counter() - t0
    assert len(calls) == 1 and 0.6 < calls[0] < 0.71
    assert wall < 1.0 + 0.1
    assert out.status == "no_solution" and out.stats["verdict"] == "no_chain"
    assert "cut short by the budget" in out.stats["verdict_detail"]
    info = out.stats["grasp_fallback"]
    assert info["tried"] is True and 0.95 < info["cut_s"] < 1.1
    assert out.time_s == pytest.approx(info["cut_s"], abs=0.01)
    deadline.check()  # the deadline ends with the block


def test_a_short_budget_holds_when_the_fallback_runs(tmp_path, monkeypatch):
    """novel_dev2 n041_tall: ``no_chain`` in ~1-2 s with cold grasps; the wider set's grasps,
    hand masks and candidates (115,704 grasps) took 1.4 s past a 3 s budget before they were
    bounded. Now the solve ends within the budget plus one unit of work, verdict ``no_chain``."""
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.world.problem import load_problem

    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path))  # grasps computed cold
    problem = load_problem(ROOT / "experiments/problems/novel_dev2/problems/n041_tall.json")
    budget = 3.0
    t = time.perf_counter()
    plan = solve(problem, "anytime", SolverConfig(budget=budget))
    wall = time.perf_counter() - t
    assert wall < budget + 0.4, wall
    assert plan.status == "no_solution"
    assert plan.stats["verdict"] == "no_chain", plan.reason
    assert plan.stats["grasp_fallback"]["tried"] is True


@pytest.mark.slow
def test_a_no_chain_problem_of_the_default_grasps_is_planned():
    """novel_dev n012_bent: no chain with the default grasps (proved over every resting
    orientation); the wider set has one of 4 poses; planned within 10 s and passes check.
    Fails with ``grasp_fallback=False`` (verdict ``no_chain``)."""
    from mjx_reorient.motion.check import check_plan
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.world.problem import load_problem

    problem = load_problem(ROOT / "experiments/problems/novel_dev/problems/n012_bent.json")
    before = solve(problem, "anytime", SolverConfig(budget=10.0, grasp_fallback=False))
    assert before.stats.get("verdict") == "no_chain", before.reason
    plan = solve(problem, "anytime", SolverConfig(budget=10.0))
    assert plan.status == "solved", plan.reason
    assert plan.stats["grasp_fallback"]["tried"] is True
    assert check_plan(plan, problem).ok
