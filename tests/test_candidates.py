"""Grasp-aware candidates, chains through shared grasps, and the no-plan verdict (issue 17)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from problem_files import FLAT, box_problem_file

from mjx_reorient.search.candidates import CandidateConfig, _chains, grasp_candidates
from mjx_reorient.search.verdicts import VERDICTS, Verdict, no_plan_verdict

ROOT = Path(__file__).resolve().parents[1]
BENT = ROOT / "experiments/results/2026-12-15/user_meshes/problems/u04_bent_04.json"


def _slab_problem(folder: Path) -> Path:
    """A slab flipped upside down: no grasp from above at the start is one at the goal."""
    ext = (0.10, 0.05, 0.022)
    start = [0.45, -0.15, ext[2] / 2, *FLAT]
    goal = [0.5, 0.15, ext[2] / 2, 0.0, 1.0, 0.0, 0.0]
    return box_problem_file(folder, ext, start, goal, name="slab", mesh="slab")


@pytest.fixture(scope="module")
def slab(tmp_path_factory):
    from mjx_reorient.motion.grasp_table import GraspTable
    from mjx_reorient.motion.sequence import Sequencer
    from mjx_reorient.world.problem import load_problem

    p = load_problem(_slab_problem(tmp_path_factory.mktemp("slab")))
    sq = Sequencer(p)
    table = GraspTable(sq, 0.07)
    paper = p.candidate_poses()[:-1]
    return p, table, paper


def test_flipped_slab_has_bridges_that_share_grasps_at_their_real_pose(slab):
    p, table, paper = slab
    goal_key = 99
    gc = grasp_candidates(p, table, goal_key, paper, CandidateConfig(n_candidates=20))
    assert gc.verdict is None and gc.n_bridges >= 1
    assert len(gc.poses) == 20 and gc.kind[0] == "bridge"
    s = table.mask("start", p.start_pose)
    g = table.mask(goal_key, p.goal_pose)
    assert not (s & g).any()  # the direct sequence shares nothing: a reorientation is needed
    shared = 0
    for i in np.flatnonzero(np.asarray(gc.kind) == "bridge"):
        m = table.mask(("cand", int(i)), gc.poses[i])  # real pose: clutter, x-y, yaw
        shared += bool((m & s).any() and (m & g).any())
        assert p.table.contains_xy(gc.poses[i][:2])
        assert abs(np.linalg.norm(gc.poses[i][3:]) - 1.0) < 1e-9
    assert shared >= 1
    # Positions beyond the start's x-y are used.
    assert np.linalg.norm(gc.poses[:, :2] - p.start_pose[:2], axis=1).max() > 0.05


def test_chain_search_finds_the_shortest_chain_and_only_through_shared_grasps():
    ns = np.array([3, 0, 0])
    ng = np.array([0, 0, 2])
    share = np.array([[0, 4, 0], [4, 0, 5], [0, 5, 0]])
    # 0 and 2 share nothing: the only chain is 0 -> 1 -> 2 (three intermediate poses).
    assert _chains(ns, ng, share, 2, 8) == []
    assert _chains(ns, ng, share, 3, 8) == [((0, 1, 2), 2)]
    share2 = share.copy()
    share2[0, 2] = share2[2, 0] = 1
    assert _chains(ns, ng, share2, 3, 8) == [((0, 2), 1)]  # shortest first


def test_verdicts_tell_impossible_from_not_found():
    assert no_plan_verdict(None, 0, 5, 0, {}, False, False).code == "no_grasp_at_start"
    assert no_plan_verdict(None, 4, 0, 0, {}, True, False).code == "no_grasp_at_goal"
    proof = Verdict("no_chain", "none")
    assert no_plan_verdict(proof, 4, 5, 0, {}, True, False).code == "no_chain"
    assert no_plan_verdict(None, 4, 5, 3, {"x": 3}, True, False).code == "budget_exhausted"
    v = no_plan_verdict(None, 4, 5, 3, {"IK failed": 3}, False, False)
    assert v.code == "planning_failed" and "IK failed" in v.text
    assert all(
        no_plan_verdict(None, *a).code in VERDICTS
        for a in [(1, 1, 0, {}, False, True), (1, 1, 0, {}, False, False)]
    )


def test_flat_bent_piece_flipped_is_impossible_with_a_verdict(tmp_path, capsys):
    """A bent flat piece (13 mm high) turned over: no resting face shares grasps with both ends,
    so `solve` exits 3 at once with the verdict, long before its budget."""
    from mjx_reorient.cli.main import main

    out = tmp_path / "plan.json"
    args = ["solve", str(BENT), "--solver", "anytime", "--budget", "10", "--out", str(out)]
    rc = main(args + ["--model", str(ROOT / "models/default")])
    assert rc == 3
    plan = json.loads(out.read_text())
    assert plan["stats"]["verdict"] == "no_chain"
    assert plan["reason"].startswith("no_chain")
    assert plan["time_s"] < 9.0
