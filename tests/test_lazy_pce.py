"""``pce_from = "first_plan"``: the model's PCE prices only from the first plan on (issue 15)."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mjx_reorient.errors import InvalidConfig, InvalidModel
from mjx_reorient.search import lazy_pce
from mjx_reorient.search.anytime import solve_anytime
from mjx_reorient.search.chains import ChainBook, PriorityConfig
from mjx_reorient.search.model import ConstantModel, get_model
from mjx_reorient.search.solvers import SolverConfig
from mjx_reorient.world.problem import sample_problem

SEED = 8  # a library problem (pill_00, 5 clutter items) with a direct solution (test_anytime)
ROOT = Path(__file__).resolve().parents[1]


class RecordingModel:
    """A pose-encoded PCE that differs from a constant (row-dependent ``m``) and records when it
    was called."""

    encoding = "euler"
    features = "pose"
    has_rpp = False
    feasible_threshold = 15.0

    def __init__(self, pce_from="first_plan"):
        self.meta = {"solver": {"pce_from": pce_from}} if pce_from else {}
        self.model_dir = "recording"
        self.calls: list[tuple[float, int]] = []

    def pce(self, x):
        self.calls.append((time.perf_counter(), len(x)))
        x = np.asarray(x, float)
        return (2.0 + np.abs(x).sum(1) % 5.0).astype(np.float32)


@pytest.fixture(scope="module")
def problem():
    from mjx_reorient.motion.grasp_table import GraspTable
    from mjx_reorient.motion.sequence import Sequencer

    p = sample_problem(SEED)
    GraspTable(Sequencer(p), 0.07)  # the object's grasps once (cached in the process)
    return p


def test_mode_comes_from_config_then_model():
    cfg = SolverConfig()
    assert lazy_pce.pce_from(cfg, RecordingModel()) == "first_plan"
    assert lazy_pce.pce_from(cfg, RecordingModel(None)) == "start"
    assert lazy_pce.pce_from(cfg, ConstantModel()) == "start"
    start = replace(cfg, priority=PriorityConfig(pce_from="start"))
    assert lazy_pce.pce_from(start, RecordingModel()) == "start"
    with pytest.raises(InvalidModel, match="pce_from"):
        lazy_pce.pce_from(cfg, RecordingModel("later"))
    with pytest.raises(InvalidConfig, match="pce_from"):
        PriorityConfig(pce_from="later")


def test_shipped_default_is_the_scene_pce_from_the_first_plan():
    lazy = get_model(ROOT / "models" / "default")
    scene = get_model(ROOT / "models" / "scene_pce")
    lazy_mlp = get_model(ROOT / "models" / "scene_lazy_mlp")
    assert lazy_pce.pce_from(SolverConfig(), lazy) == "first_plan"
    assert lazy_pce.pce_from(SolverConfig(), scene) == "start"
    net = lazy.meta["networks"]["pce"]
    assert net["kind"] == "pce_scene" and net["trunk"] and list(net["hidden"]) == [128, 32]
    assert lazy.input_dim == scene.input_dim
    x = np.random.default_rng(0).normal(size=(7, lazy.input_dim)).astype(np.float32)
    assert np.array_equal(lazy_mlp.pce(x), scene.pce(x))  # the same [256, 128] weights
    assert not np.allclose(lazy.pce(x), scene.pce(x))  # the default has its own


def test_reprice_replaces_predictions_of_unplanned_rows(problem):
    from mjx_reorient.motion.grasp_table import GraspTable
    from mjx_reorient.motion.sequence import Sequencer

    p = problem
    sq = Sequencer(p)
    table = GraspTable(sq, 0.07)
    cands = p.candidate_poses(2, 2, 0)
    model = RecordingModel()
    book = ChainBook(sq, table, cands, lazy_pce.FirstPlanStandIn(model))
    book.add([((), (0,)), ((0,), (0, 1)), ((), (1,))])
    assert not model.calls and np.all(book.pred == 4.0)
    book.real[0] = 3.5  # planned
    n = book.reprice(model)
    assert n == len(book.pred) - 1 and model.calls[-1][1] == n
    assert book.pred[0] == 4.0 and book.model is model
    assert not np.allclose(book.pred[1:], 4.0)
    est, _ = book.estimates()
    rows = book._segs_arr[0]
    assert est[0] == pytest.approx(10 * (3.5 + book.pred[rows[1]]))
    book.add([((0,), (1, 0))])  # new segments: the model's own prices now
    assert len(model.calls) == 2


def test_no_pce_call_before_the_first_plan(problem):
    model = RecordingModel()
    t0 = time.perf_counter()
    plan = solve_anytime(problem, SolverConfig(budget=6.0), model)
    assert plan.status == "solved"
    first = t0 + plan.first_solution_s
    assert model.calls, "the model's PCE never priced (it must from the first plan on)"
    assert all(t >= first for t, _ in model.calls), "the PCE ran before the first plan"
    assert plan.stats["pce_from"] == "first_plan" and plan.stats["repriced_rows"] > 0
    # The first pass is --model none's: the same first plan.
    none = solve_anytime(problem, SolverConfig(budget=6.0), ConstantModel())
    assert plan.anytime[0][1] == pytest.approx(none.anytime[0][1])
    # From the start (the model's own mode without the field), the PCE prices the first pass.
    start = RecordingModel(None)
    t0 = time.perf_counter()
    plan = solve_anytime(problem, SolverConfig(budget=6.0), start)
    assert plan.status == "solved" and start.calls[0][0] < t0 + plan.first_solution_s


def test_first_pass_model_is_a_pose_pce_named_by_the_model(tmp_path, problem):
    from solver_model import write_test_model

    from mjx_reorient.learn.infer import load_model
    from mjx_reorient.search.anytime import Search

    write_test_model(tmp_path / "cheap")
    model = RecordingModel()
    model.model_dir = tmp_path / "main"
    model.model_dir.mkdir()
    model.meta["solver"]["first_pass_model"] = "../cheap"
    s = Search(problem, SolverConfig(budget=5.0), model, "anytime", None)
    assert lazy_pce.begin(s)
    stand_in = s.book.model
    assert isinstance(stand_in, lazy_pce.FirstPlanStandIn) and stand_in.model is model
    x = np.random.default_rng(1).normal(size=(4, stand_in.cheap.input_dim)).astype(np.float32)
    assert np.allclose(stand_in.pce(x), load_model(tmp_path / "cheap").pce(x))
    assert s.timing["first_pass_model"] == "../cheap"
    model.meta["solver"]["first_pass_model"] = str(ROOT / "models" / "scene_pce")
    s = Search(problem, SolverConfig(budget=5.0), model, "anytime", None)
    with pytest.raises(InvalidModel, match="not a pose-encoded PCE"):
        lazy_pce.begin(s)
