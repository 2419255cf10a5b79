"""``--model none``: the anytime solver with a constant PCE and no RPP (the ablation's baseline)."""

from __future__ import annotations

import numpy as np

from mjx_reorient.cli.main import main
from mjx_reorient.motion.check import check_plan
from mjx_reorient.motion.plan import load_plan
from mjx_reorient.search.chains import ChainBook
from mjx_reorient.search.model import ConstantModel, get_model, solver_model
from mjx_reorient.world.problem import sample_problem, save_problem

SEED = 8  # a library problem (pill_00, 5 clutter items) with a direct solution (test_anytime)


def test_none_is_a_constant_model_without_rpp():
    for name in ("none", "None", "NONE"):
        m = get_model(name)
        assert isinstance(m, ConstantModel) and not m.has_rpp
    m = solver_model("anytime", "none")
    pred = m.pce(np.zeros((5, 16)))
    assert pred.shape == (5,) and np.all(pred == m.m)
    assert np.all(pred < m.feasible_threshold)  # nothing is predicted to fail
    assert solver_model("es", "none") is None  # ES needs no model at all


def test_constant_pce_orders_by_real_costs(tmp_path):
    """Chains are priced at the constant per segment not yet planned, so the book's estimates
    are 10 * m * (number of segments) before any real planning."""
    from mjx_reorient.motion.grasp_table import GraspTable
    from mjx_reorient.motion.sequence import Sequencer

    p = sample_problem(SEED)
    sq = Sequencer(p)
    table = GraspTable(sq, 0.07)
    cands = p.candidate_poses(2, 2, 0)
    book = ChainBook(sq, table, cands, ConstantModel(3.0))
    book.add([((), (0,)), ((0,), (0, 1))])
    est, maybe = book.estimates(15.0)
    assert np.allclose(est, [10 * 3.0 * 2, 10 * 3.0 * 4]) and maybe.all()


def test_cli_solve_with_model_none(tmp_path, capsys):
    pf = save_problem(sample_problem(SEED), tmp_path / "p.json")
    out = tmp_path / "plan.json"
    args = ["solve", str(pf), "--solver", "anytime", "--model", "none"]
    rc = main(args + ["--out", str(out), "--budget", "10"])
    assert rc == 0, capsys.readouterr()
    plan, prob = load_plan(out)
    assert plan.solver == "anytime" and plan.status == "solved"
    assert plan.stats.get("order", "direct first (no RPP)") == "direct first (no RPP)"
    assert "candidates" not in plan.stats  # no Q-values without an RPP
    assert check_plan(plan, prob).ok
