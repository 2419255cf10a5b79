"""Solvers that turn a problem into a plan. ES: the paper's Exhaustive Solver, real planning only.

ES traverses the whole reorientation candidate set (the goal pose included, i.e. the direct
sequence) and, for each pose, the grasp pairs ``(g_0, g_I)`` that are collision-free where they
are used, plans every sequence with real IK and OMPL planning (:mod:`mjx_reorient.motion.sequence`), and
keeps the one of minimum cost. It records the anytime curve of improvements on the way. Segments
shared by several sequences are planned once (the sequencer caches them).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion import grasps as grasplib
from mjx_reorient.motion.grasp_table import GraspTable
from mjx_reorient.motion.plan import Plan
from mjx_reorient.motion.planning import PlannerConfig
from mjx_reorient.motion.sequence import SequenceConfig, Sequencer
from mjx_reorient.search.chains import PriorityConfig
from mjx_reorient.world.problem import Problem

__all__ = [
    "SolverConfig",
    "FAILURE_KINDS",
    "solve_es",
]


@dataclass(frozen=True)
class SolverConfig:
    """Settings shared by the solvers."""

    budget: float = 60.0
    """Wall-clock budget in [s]; the solver returns its best plan when it runs out."""
    max_grasps: int = 6
    """Grasps tried per pair of poses: the best by quality among those collision-free and
    reachable at both (after every filter; mutually apart)."""
    m: int = 5
    """Stable normals sampled for the candidate set (the paper's m)."""
    n: int = 6
    """Rotations about each normal (the paper's n)."""
    transit_time_limit: float = 0.3
    """OMPL time limit in [s] per transit query; running out is a planning failure (cost 20)."""
    planner: str = "rrtconnect"
    """Transit planner: ``"rrtconnect"`` or ``"rrt"`` (the paper's)."""
    seed: int = 0
    """Seed of the planners and the candidate sampling."""
    sequence: SequenceConfig = field(default_factory=SequenceConfig)
    """Approach, lift and retreat distances; its planner settings are replaced by the fields above."""
    grasps: grasplib.GraspConfig | None = None
    """Grasp settings of ES's grasp table; None: the defaults with a hand margin 1 mm above the
    planner's padding and the sequence's approach distance (:class:`GraspTable`)."""
    priority: PriorityConfig = field(default_factory=PriorityConfig)
    """Settings of the PCE/RPP-prioritized solvers (``anytime``, ``esce``); ES ignores them."""
    prefilter: bool = True
    """Screen every sequence before planning it: its IK and straight pieces (approach, lift,
    set-down, retreats; :meth:`~mjx_reorient.motion.sequence.Sequencer.screen`, the segments'
    own pieces), so only sequences that can fail nowhere but in a transit are planned; and the
    hand masks of all candidate poses computed together. Exact: the same plans; False is the
    path before issue 16 (one pose's mask at a time, every sequence planned)."""
    rest_check: bool = True
    """:func:`~mjx_reorient.search.dispatch.solve` settles the object alone at the goal and the
    start in MuJoCo first: a goal it does not stay at is refused (``goal_not_at_rest``), an end
    it moves from is warned about (:mod:`~mjx_reorient.search.rest_verdict`); the anytime solver
    plans no chain through a placement it does not stay at (:mod:`~.rest_screen`)."""
    grasp_fallback: bool = True
    """:func:`~mjx_reorient.search.dispatch.solve` runs the solver again with a wider grasp set
    (:mod:`~.grasp_fallback`: 8 fingertip depths, quality threshold 0.3) when the first run ends
    with ``no_chain``, within the budget left; other outcomes are returned unchanged."""

    def __post_init__(self):
        if not (np.isfinite(self.budget) and self.budget > 0):
            raise InvalidConfig(f"budget must be a positive number of seconds, got {self.budget!r}")
        if self.max_grasps < 1:
            raise InvalidConfig(f"max_grasps must be >= 1, got {self.max_grasps}")
        if self.m < 1 or self.n < 1:
            raise InvalidConfig(f"m and n must be >= 1, got m={self.m}, n={self.n}")
        if self.seed < 0:
            raise InvalidConfig(f"seed must be >= 0, got {self.seed}")


MASK_AHEAD = 6
"""Candidates whose hand masks ES computes in one pass when it reaches the first of them."""

FAILURE_KINDS = (
    "no_grasp_at_start",
    "no_grasp_at_goal",
    "no_grasp_at_candidate",
    "no_shared_grasp",
    "ik_unreachable",
    "planning_failed",
    "budget_exhausted",
)
"""Names of the failure kinds counted in ``plan.stats["failures_by_kind"]``:

* ``no_grasp_at_start`` / ``no_grasp_at_goal``: no grasp whose hand is collision-free (table,
  clutter, object, along the approach) at that pose (nothing else can be tried);
* ``no_grasp_at_candidate``: the same at a reorientation candidate (per candidate);
* ``no_shared_grasp``: free grasps exist at both poses of a transfer (start and goal, start and
  candidate k, or k and goal) but none is free at both;
* ``ik_unreachable``: shared free grasps exist but none has a collision-free IK solution at both;
* ``planning_failed``: a sequence was tried and a straight move, IK of a set-down or a transit
  failed (per sequence; the detailed reasons are in ``stats["failures"]``);
* ``budget_exhausted``: the time budget ran out before every candidate was tried.
"""


def _no_solution(problem: Problem, reason: str, elapsed: float, stats: dict) -> Plan:
    return Plan(
        status="no_solution",
        start_pose=problem.start_pose,
        goal_pose=problem.goal_pose,
        reason=reason,
        time_s=elapsed,
        solver="es",
        stats=stats,
    )


def _describe(kinds: dict[str, int], detail: dict[str, int], untried: int) -> str:
    """One line naming the failure kinds, most frequent first."""
    words = {
        "no_grasp_at_candidate": "reorientation candidates without a free grasp",
        "no_shared_grasp": "pose pairs sharing no free grasp",
        "ik_unreachable": "pose pairs whose shared grasps have no collision-free IK",
        "planning_failed": "sequences failed in planning",
    }
    parts = [
        f"{n} {words[k]}" for k, n in sorted(kinds.items(), key=lambda kv: -kv[1]) if k in words
    ]
    if "budget_exhausted" in kinds:
        parts.append(f"budget exhausted with {untried} candidates untried")
    if detail:
        top = sorted(detail.items(), key=lambda kv: -kv[1])[:2]
        parts.append("most often: " + "; ".join(f"{v}x {k}" for k, v in top))
    return ", ".join(parts)


def solve_es(problem: Problem, config: SolverConfig = SolverConfig()) -> Plan:
    """The Exhaustive Solver: every candidate pose and grasp pair, real planning, minimum cost.

    A plan without a solution names why in ``reason`` and counts every failure by kind in
    ``stats["failures_by_kind"]`` (see :data:`FAILURE_KINDS`).
    """
    t0 = time.perf_counter()
    seq_cfg = replace(
        config.sequence,
        planner=PlannerConfig(
            planner=config.planner, time_limit=config.transit_time_limit, seed=config.seed
        ),
    )
    sq = Sequencer(problem, seq_cfg)
    table = GraspTable(sq, seq_cfg.max_grasp_width, config.grasps, batched=config.prefilter)
    cands = problem.candidate_poses(
        m=config.m,
        n=config.n,
        seed=config.seed,
    )
    goal_k = len(cands) - 1
    table.prefetch([("start", problem.start_pose), (goal_k, problem.goal_pose)])
    m_start = table.mask("start", problem.start_pose)
    m_goal = table.mask(goal_k, problem.goal_pose)
    kinds: dict[str, int] = {}
    stats = {
        "n_candidates": len(cands),
        "n_grasps": int(len(table.grasps.width)),
        "n_usable_at_start": int(m_start.sum()),
        "n_usable_at_goal": int(m_goal.sum()),
    }
    if not m_start.any() or not m_goal.any():
        where = [w for w, m in (("start", m_start), ("goal", m_goal)) if not m.any()]
        for w in where:
            kinds[f"no_grasp_at_{w}"] = 1
        stats.update(
            n_sequences=0,
            n_segments=0,
            n_transits=0,
            budget_exhausted=False,
            failures={},
            candidate_costs=[None] * len(cands),
            candidate_done=[True] * len(cands),
        )
        stats["failures_by_kind"] = kinds
        reason = (
            f"no collision-free grasp at the {' and '.join(where)} pose"
            f"{'s' if len(where) > 1 else ''} ({len(table.grasps.width)} grasps of the object "
            "checked; 0 sequences tried)"
        )
        return _no_solution(problem, reason, time.perf_counter() - t0, stats)
    best = None
    anytime: list[list[float]] = []
    first = None
    n_seq = 0
    n_screened = 0
    reasons: dict[str, int] = {}
    no_grasp_at: list[int] = []
    # Per candidate: best real cost found (None: none feasible) and whether all its pairs were tried.
    cand_cost: list = [None] * len(cands)
    cand_done = [False] * len(cands)
    out_of_time = False
    n_visited = 0

    def count(kind: str) -> None:
        kinds[kind] = kinds.get(kind, 0) + 1

    order = [goal_k] + list(range(goal_k))  # the direct sequence first
    for pos, k in enumerate(order):
        if out_of_time or time.perf_counter() - t0 > config.budget:
            out_of_time = True
            break
        n_visited += 1
        pose = cands[k]
        if k != goal_k:  # the masks of the next few candidates in one pass (not all: the first
            # plan may come before the later ones are needed)
            ahead = order[pos : pos + MASK_AHEAD]
            table.prefetch([(int(j), cands[j]) for j in ahead if j != goal_k])
        if k != goal_k and not table.mask(k, pose).any():
            count("no_grasp_at_candidate")
            no_grasp_at.append(int(k))
            cand_done[k] = True
            continue
        deadline = t0 + config.budget
        g0s, why = table.top(("start", k), config.max_grasps, deadline)
        gis = [None]  # the direct sequence has no second grasp
        if not why and k != goal_k:
            gis, why = table.top((k, goal_k), config.max_grasps, deadline)
        if why == "out_of_time":
            out_of_time = True
            break
        if why:
            count(why)
            cand_done[k] = True
            continue
        for g0 in g0s:
            for gi in gis:
                if time.perf_counter() - t0 > config.budget:
                    out_of_time = True
                    break
                t_g0 = table.world(g0, problem.start_pose)
                if config.prefilter:
                    if gi is None:
                        chain = ([problem.start_pose, problem.goal_pose], [t_g0], [table.width(g0)])
                    else:
                        chain = (
                            [problem.start_pose, pose, problem.goal_pose],
                            [t_g0, table.world(gi, pose)],
                            [table.width(g0), table.width(gi)],
                        )
                    bad = sq.screen(*chain)
                    if bad is not None:  # fails outside a transit: it would fail when planned
                        n_screened += 1
                        count("planning_failed")
                        reasons[bad[1]] = reasons.get(bad[1], 0) + 1
                        continue
                if gi is None:
                    res = sq.sequence(None, k, g0, t_g0, table.width(g0))
                else:
                    res = sq.sequence(
                        pose,
                        k,
                        g0,
                        t_g0,
                        table.width(g0),
                        gi,
                        table.world(gi, pose),
                        table.width(gi),
                    )
                n_seq += 1
                if res.success and (cand_cost[k] is None or res.cost < cand_cost[k]):
                    cand_cost[k] = float(res.cost)
                if res.success:
                    if best is None or res.cost < best.cost:
                        best = res
                        now = time.perf_counter() - t0
                        first = now if first is None else first
                        anytime.append([now, res.cost])
                else:
                    count("planning_failed")
                    reasons[res.reason] = reasons.get(res.reason, 0) + 1
            if out_of_time:
                break
        cand_done[k] = not out_of_time
    if out_of_time:
        count("budget_exhausted")
    elapsed = time.perf_counter() - t0
    stats.update(
        n_sequences=n_seq,
        n_screened=n_screened,
        n_segments=sq.n_segments_planned,
        n_transits=sq.n_transits,
        n_candidates_visited=n_visited,
        budget_exhausted=out_of_time,
        failures=reasons,
        failures_by_kind=kinds,
        candidates_without_grasp=no_grasp_at,
        candidate_costs=cand_cost,
        candidate_done=cand_done,
    )
    if best is None:
        why = (
            "time budget exhausted before any feasible sequence"
            if out_of_time
            else "no feasible sequence"
        )
        detail = _describe(kinds, reasons, len(cands) - n_visited)
        reason = f"{why} ({n_seq} sequences tried; {detail})"
        return _no_solution(problem, reason, elapsed, stats)
    stats["segment_costs"] = best.segment_costs
    return Plan.solved(
        problem,
        best,
        time_s=elapsed,
        first_solution_s=first,
        anytime=np.asarray(anytime),
        solver="es",
        stats=stats,
    )
