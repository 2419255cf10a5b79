"""The anytime prioritized solver: budget, trace, atomic plan file, Ctrl-C, model errors."""

from __future__ import annotations

import _thread
import json
import signal
import threading
import time

import numpy as np
import pytest
from problem_files import FLAT, box_problem_file
from solver_model import write_test_model

from mjx_reorient.cli.main import main
from mjx_reorient.errors import InvalidModel
from mjx_reorient.learn.infer import load_model
from mjx_reorient.motion.check import check_plan
from mjx_reorient.motion.plan import Plan, load_plan
from mjx_reorient.search.anytime import solve_anytime
from mjx_reorient.search.batch import PlanWriter
from mjx_reorient.search.chains import ChainBook, PriorityConfig
from mjx_reorient.search.dispatch import solve
from mjx_reorient.search.model import get_model
from mjx_reorient.search.solvers import SolverConfig
from mjx_reorient.world.problem import sample_problem, save_problem

SEED = 8  # a library problem (pill_00, 5 clutter items) with a direct solution


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return write_test_model(tmp_path_factory.mktemp("model"))


@pytest.fixture(scope="module")
def model(model_dir):
    return load_model(model_dir)


@pytest.fixture(scope="module")
def problem():
    """The problem, with its object's grasps computed once (they are cached per object in the
    process; computing them is set-up that no budget interrupts, 1-5 s on a loaded CPU)."""
    from mjx_reorient.motion.grasp_table import GraspTable
    from mjx_reorient.motion.sequence import Sequencer

    p = sample_problem(SEED)
    GraspTable(Sequencer(p), 0.07)
    return p


@pytest.fixture(scope="module")
def solved(problem, model):
    """One anytime run with every improvement kept (budget 6 s)."""
    seen = []
    t = time.perf_counter()
    plan = solve(problem, "anytime", SolverConfig(budget=6.0), model, on_improvement=seen.append)
    return plan, seen, time.perf_counter() - t


def test_budget_respected_and_trace_monotone(solved):
    plan, seen, wall = solved
    assert plan.status == "solved", plan.reason
    assert wall <= 1.10 * 6.0 and plan.time_s <= 1.10 * 6.0
    tr = plan.anytime
    assert len(tr) == len(seen) >= 1
    assert np.all(np.diff(tr[:, 0]) >= 0) and np.all(np.diff(tr[:, 1]) < 0)
    assert plan.cost == pytest.approx(tr[-1, 1])
    assert plan.first_solution_s == pytest.approx(tr[0, 0])
    assert [p.cost for p in seen] == pytest.approx(list(tr[:, 1]))


def test_plan_passes_check(solved, problem):
    plan, _, _ = solved
    report = check_plan(plan, problem)
    assert report.ok, report.errors


def test_short_budget_is_respected(problem, model):
    for budget in (3.0, 5.0):  # >> one pose's grasp filtering, which is not interrupted
        t = time.perf_counter()
        plan = solve_anytime(problem, SolverConfig(budget=budget), model)
        assert time.perf_counter() - t <= 1.10 * budget, budget
        assert plan.status in ("solved", "no_solution")


@pytest.fixture
def ctrl_c():
    """Python's own SIGINT handler for the test: a shell that starts the suite in the background
    hands it SIGINT ignored, and ``_thread.interrupt_main`` then does nothing."""
    prev = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, prev)


def test_keyboard_interrupt_returns_best_so_far(problem, model, ctrl_c):
    def interrupt(plan):
        _thread.interrupt_main()  # Ctrl-C, delivered in the middle of the search

    plan = solve_anytime(problem, SolverConfig(budget=30.0), model, on_improvement=interrupt)
    assert plan.status == "solved"
    assert plan.stats["interrupted"] is True
    assert len(plan.anytime) == 1 and plan.time_s < 30.0


def test_interrupt_swallowed_by_a_callback_still_ends_the_search(problem, model, ctrl_c):
    """Ctrl-C that lands in a callback which swallows it (as OMPL's C++ validity-check trampoline
    does) still ends the search at the next chain (search/interrupt.py)."""

    def interrupt_and_swallow(plan):
        try:
            _thread.interrupt_main()
            time.sleep(0.05)  # the handler runs here and raises
        except KeyboardInterrupt:
            pass

    plan = solve_anytime(
        problem, SolverConfig(budget=30.0), model, on_improvement=interrupt_and_swallow
    )
    assert plan.status == "solved"
    assert plan.stats["interrupted"] is True
    assert len(plan.anytime) == 1 and plan.time_s < 30.0


def test_plan_file_replaced_atomically(tmp_path, problem):
    """A reader polling the file while improvements are written only ever sees whole plans."""
    out = tmp_path / "plan.json"
    writer = PlanWriter(out, problem)
    base = Plan(status="no_solution", start_pose=problem.start_pose, goal_pose=problem.goal_pose)
    big = {"padding": list(range(20000))}  # files of ~100 kB, so a torn write would show
    stop = threading.Event()
    reads, bad = [], []

    def reader():
        while not stop.is_set():
            if out.exists():
                try:
                    Plan.from_dict(json.loads(out.read_text()))
                    reads.append(1)
                except Exception as e:  # a partial or invalid file
                    bad.append(repr(e))

    th = threading.Thread(target=reader)
    th.start()
    try:
        for i in range(30):
            plan = Plan(
                status="no_solution",
                reason=f"improvement {i}",
                start_pose=base.start_pose,
                goal_pose=base.goal_pose,
                stats=big,
            )
            writer(plan)
    finally:
        stop.set()
        th.join()
    assert not bad and reads
    assert writer.n_writes == 30
    names = {p.name for p in tmp_path.iterdir()}
    assert {"plan.json", "plan.problem.json", "plan.scene.xml"} <= names
    assert not [n for n in names if n.endswith(".tmp")]  # no temporary file left behind
    loaded, _ = load_plan(out)
    assert loaded.reason == "improvement 29"


def test_cli_writes_first_plan_and_checks(tmp_path, problem, model_dir, capsys):
    pf = save_problem(problem, tmp_path / "p.json")
    out = tmp_path / "out" / "plan.json"
    rc = main(
        ["solve", str(pf), "--solver", "anytime", "--model", str(model_dir)]
        + ["--out", str(out), "--budget", "10"]
    )
    assert rc == 0, capsys.readouterr()
    plan, prob = load_plan(out)
    assert plan.solver == "anytime" and plan.status == "solved"
    assert main(["check", str(out)]) == 0


def test_missing_or_broken_model_is_one_line(tmp_path, problem, model_dir, capsys):
    with pytest.raises(InvalidModel):
        get_model(tmp_path / "none")
    pf = save_problem(problem, tmp_path / "p.json")
    args = ["solve", str(pf), "--solver", "anytime", "--out", str(tmp_path / "o.json")]
    assert main(args + ["--model", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "model" in err
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "model.json").write_text((model_dir / "model.json").read_text()[:50])
    assert main(args + ["--model", str(broken)]) == 2
    assert capsys.readouterr().err.strip().count("\n") == 0


def test_chain_keys_match_the_sequencer(problem, model):
    """Single-step chains use Sequencer.sequence's segment keys (one cache with ES)."""
    from mjx_reorient.motion.grasp_table import GraspTable
    from mjx_reorient.motion.sequence import Sequencer

    sq = Sequencer(problem)
    book = ChainBook(sq, GraspTable(sq, 0.07), np.repeat(problem.goal_pose[None], 4, 0), model)
    g = book.goal_k
    assert book.segment_keys((), (3,)) == [("pick", 3), ("place0", 3, g)]
    assert book.segment_keys((1,), (3, 5)) == [
        ("pick", 3),
        ("place0", 3, 1),
        ("pick-i", 3, 1, 5),
        ("place-i", 1, 5),
    ]
    keys = book.segment_keys((1, 2), (3, 5, 7))
    assert keys[-1] == ("place-i", 2, 7) and len(keys) == 6
    book.add([((1, 2), (3, 5, 7)), ((1,), (3, 5)), ((), (3,))])
    assert len(book.pred) == 8  # 6, + the single step's last place, + the direct place
    est, ok = book.estimates()
    assert est.shape == (3,) and ok.all()


def test_priority_config_validates():
    from mjx_reorient.errors import InvalidConfig

    with pytest.raises(InvalidConfig):
        PriorityConfig(max_depth=5)
    with pytest.raises(InvalidConfig):
        PriorityConfig(grasps_per_pose=0)


def _mesh_problem(folder, name="cube"):
    """A user mesh (an STL written here) and two poses: all a user needs."""
    q = [np.cos(np.pi / 12), 0.0, 0.0, np.sin(np.pi / 12)]  # 30 deg about z
    start, goal = [0.45, -0.12, 0.025, *FLAT], [0.5, 0.12, 0.025, *q]
    return box_problem_file(folder, (0.05, 0.05, 0.05), start, goal, name=name, mesh=name)


def test_solve_batch_with_a_user_mesh(tmp_path, problem, model_dir, capsys):
    mesh_file = _mesh_problem(tmp_path)
    save_problem(problem, tmp_path / "library.json")
    args = ["solve-batch", str(tmp_path), "--model", str(model_dir), "--budget", "12"]
    rc = main(args + ["--workers", "2"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "solved 2 of 2" in out
    rows = (tmp_path / "summary.csv").read_text().strip().splitlines()
    assert rows[0].startswith("problem,status,cost,time_s,first_solution_s")
    assert len(rows) == 3
    for stem in ("cube", "library"):
        plan, prob = load_plan(tmp_path / f"{stem}.plan.json")
        assert plan.status == "solved" and check_plan(plan, prob).ok
    assert mesh_file.exists()
    # A second run skips the plans and their companions (only problem files are solved).
    from mjx_reorient.search.batch import find_problems

    assert [p.name for p in find_problems(tmp_path)] == ["cube.json", "library.json"]


def test_sigint_to_the_cli_keeps_the_best_plan(tmp_path, problem, model_dir):
    """Ctrl-C (SIGINT) to a running `mjx-reorient solve`: the plan on disk stays a whole plan
    and the process ends with the best plan so far written."""
    import os
    import signal
    import subprocess
    import sys

    pf = save_problem(problem, tmp_path / "p.json")
    out = tmp_path / "plan.json"
    cmd = [sys.executable, "-m", "mjx_reorient.cli.main", "solve", str(pf), "--solver"]
    cmd += ["anytime", "--model", str(model_dir), "--budget", "120", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t = time.perf_counter()
    while not out.exists() and proc.poll() is None and time.perf_counter() - t < 100:
        time.sleep(0.01)
    assert out.exists(), proc.communicate()
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    plan, _ = load_plan(out)
    assert plan.status == "solved", err
    if proc.returncode == 0:  # the solver caught it (else it arrived after the search ended)
        assert plan.stats["interrupted"] or plan.time_s < 120


@pytest.mark.slow
def test_two_intermediate_poses_when_one_is_not_enough(tmp_path, model):
    """The prism of experiments/multistep.py, rolled 180 deg, 0.66 m from the base: every
    single-step chain fails, a chain through two placements succeeds and passes check_plan."""
    import sys
    from dataclasses import replace
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    from multistep import prism_problem

    from mjx_reorient.world.problem import load_problem

    problem = load_problem(prism_problem(tmp_path, 180.0, 8, 0.66, 0.15))
    base = SolverConfig(budget=300.0, priority=PriorityConfig(candidates="paper"))  # the m x n set
    one = solve_anytime(problem, replace(base, priority=replace(base.priority, max_depth=1)), model)
    assert one.status == "no_solution" and not one.stats["budget_exhausted"]
    two = solve_anytime(problem, replace(base, priority=replace(base.priority, max_depth=2)), model)
    assert two.status == "solved" and len(two.reorientation_poses) == 2
    assert check_plan(two, problem).ok
