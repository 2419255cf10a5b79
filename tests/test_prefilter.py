"""Issue 16's exact pre-filters: batched hand masks equal the per-pose filter, the sequencer's
screen fails exactly the sequences that fail outside a transit, and ES finds the same plan with
them as without."""

from __future__ import annotations

import numpy as np
import pytest
from problem_files import BOX, box_clutter, box_problem_file, tower_clutter, yaw_quat

from mjx_reorient.motion.grasp_table import GraspTable
from mjx_reorient.motion.prefilter import hand_masks
from mjx_reorient.motion.sequence import Sequencer
from mjx_reorient.search.solvers import SolverConfig, solve_es
from mjx_reorient.world.problem import load_problem

TRANSIT = ("transit to the pre-grasp failed", "transit while holding failed")


@pytest.fixture(scope="module")
def problem(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("prefilter")
    h = BOX[2] / 2
    clutter = [
        tower_clutter(),
        box_clutter([0.02, 0.02, 0.04], [0.62, 0.1, 0.04, 1, 0, 0, 0]),
    ]
    start = [0.5, 0.1, h, *yaw_quat(0.2)]
    goal = [0.5, -0.15, h, 0.0, 1.0, 0.0, 0.0]  # upside down: needs a regrasp
    return load_problem(box_problem_file(tmp, BOX, start, goal, clutter, scale=1.0))


def test_hand_masks_equal_the_per_pose_filter(problem):
    sq = Sequencer(problem)
    table = GraspTable(sq, 0.07)
    cands = problem.candidate_poses(m=3, n=4)
    poses = [problem.start_pose, *cands]
    batched = hand_masks(table.filter, poses)
    table.filter.batched = False  # the reference: PoseFilter.free from the boxes' corners
    some = False
    for pose, (mask, quality) in zip(poses, batched, strict=True):
        m0, q0 = table.filter.free(pose)
        assert np.array_equal(mask, m0)
        assert np.array_equal(quality, q0)
        some |= bool(m0.any()) and not m0.all()
    assert some  # the filter kept some grasps and dropped others somewhere
    only = np.flatnonzero(batched[0][0])[::3]
    m_only = hand_masks(table.filter, [problem.start_pose], only=only)[0][0]
    assert np.array_equal(m_only, table.filter.free(problem.start_pose, only=only)[0])


def test_screen_fails_exactly_outside_transits(problem):
    """A sequence the screen fails, fails when planned; one it passes fails only in a transit;
    and planning reuses the screen's pieces (no straight move solved twice)."""
    sq = Sequencer(problem)
    table = GraspTable(sq, 0.07)
    cands = problem.candidate_poses(m=3, n=4)
    goal_k = len(cands) - 1
    table.mask("start", problem.start_pose)
    table.mask(goal_k, problem.goal_pose)
    p0 = problem.start_pose
    n_fail = n_pass = 0
    for k in range(goal_k + 1):
        table.mask(k, cands[k])
        g0s, _ = table.top(("start", k), 3)
        gis, _ = ([None], None) if k == goal_k else table.top((k, goal_k), 2)
        for g0 in g0s:
            for gi in gis:
                t0 = table.world(g0, p0)
                if gi is None:
                    chain = ([p0, problem.goal_pose], [t0], [table.width(g0)])
                else:
                    chain = (
                        [p0, cands[k], problem.goal_pose],
                        [t0, table.world(gi, cands[k])],
                        [table.width(g0), table.width(gi)],
                    )
                bad = sq.screen(*chain)
                n_straight = len(sq._straight_cache)
                if gi is None:
                    res = sq.sequence(None, k, g0, t0, table.width(g0))
                else:
                    res = sq.sequence(
                        cands[k], k, g0, t0, table.width(g0), gi, *chain[1][1:], chain[2][1]
                    )
                if bad is not None:
                    n_fail += 1
                    assert not res.success
                else:
                    n_pass += 1
                    assert res.success or res.reason in TRANSIT
                    assert len(sq._straight_cache) == n_straight  # every piece was screened
    assert n_fail and n_pass


@pytest.mark.slow
def test_es_same_plan_with_and_without_prefilter(problem):
    cfg = dict(budget=300, max_grasps=3)
    a = solve_es(problem, SolverConfig(prefilter=False, **cfg))
    b = solve_es(problem, SolverConfig(prefilter=True, **cfg))
    assert a.status == b.status == "solved"
    assert a.cost == b.cost
    assert len(a.steps) == len(b.steps)
    for x, y in zip(a.steps, b.steps, strict=True):
        assert x.kind == y.kind
        assert (x.q is None) == (y.q is None)
        if x.q is not None:
            assert np.array_equal(x.q, y.q)
    sa, sb = a.stats, b.stats
    assert sb["n_sequences"] + sb["n_screened"] == sa["n_sequences"]
    assert sb["n_sequences"] <= sa["n_sequences"]
    assert sb["n_transits"] <= sa["n_transits"]
