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
from mjx_reorient.geometry import pose_to_matrix
from mjx_reorient.motion import grasps as grasplib
from mjx_reorient.motion.plan import Plan
from mjx_reorient.motion.planning import PlannerConfig
from mjx_reorient.motion.sequence import SequenceConfig, Sequencer
from mjx_reorient.world.placements import candidate_poses
from mjx_reorient.world.problem import Problem

__all__ = ["SolverConfig", "SOLVERS", "solve", "solve_es", "GraspTable"]


@dataclass(frozen=True)
class SolverConfig:
    """Settings shared by the solvers."""

    budget: float = 60.0
    """Wall-clock budget in [s]; the solver returns its best plan when it runs out."""
    max_grasps: int = 6
    """Grasps tried per object pose (the best by quality among the collision-free ones)."""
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

    def __post_init__(self):
        if not (np.isfinite(self.budget) and self.budget > 0):
            raise InvalidConfig(f"budget must be a positive number of seconds, got {self.budget!r}")
        if self.max_grasps < 1:
            raise InvalidConfig(f"max_grasps must be >= 1, got {self.max_grasps}")
        if self.m < 1 or self.n < 1:
            raise InvalidConfig(f"m and n must be >= 1, got m={self.m}, n={self.n}")
        if self.seed < 0:
            raise InvalidConfig(f"seed must be >= 0, got {self.seed}")


class GraspTable:
    """The object's grasps and, per object pose, which of them are usable there.

    Args:
        sequencer: provides the scene.
        max_width: widest usable grasp in [m].
    """

    def __init__(self, sequencer: Sequencer, max_width: float):
        self.sequencer = sequencer
        problem = sequencer.problem
        # The hand filter's margin exceeds the planner's collision padding, so a grasp it keeps
        # is not rejected again by the padded IK validity check.
        self.config = grasplib.GraspConfig(hand_margin=sequencer.checker.padding + 0.001)
        self.grasps = grasplib.AntipodalGraspPlanner(self.config).object_grasps(problem.obj)
        self.usable = np.asarray(self.grasps.width) <= max_width
        self._masks: dict = {}

    def mask(self, key, pose: np.ndarray) -> np.ndarray:
        """(G,) bool: grasps whose hand is collision-free with the object at ``pose``."""
        if key not in self._masks:
            posed = grasplib.posed_grasps(
                self.sequencer.problem, self.sequencer.problem.obj, pose, self.grasps, self.config
            )
            ok = np.zeros(len(self.grasps.width), dtype=bool)
            ok[np.asarray(posed.index, dtype=int)] = True
            self._masks[key] = ok & self.usable
        return self._masks[key]

    def top(self, mask: np.ndarray, k: int, poses=()) -> list[int]:
        """Indices of the ``k`` best grasps (by quality) where ``mask`` holds and that are
        kinematically reachable (collision-free IK) with the object at each of ``poses``."""
        idx = np.flatnonzero(mask)
        order = np.argsort(-np.asarray(self.grasps.quality)[idx], kind="stable")
        out = []
        for g in idx[order]:
            if all(self.sequencer.reachable(p, self.world(int(g), p)) for p in poses):
                out.append(int(g))
                if len(out) == k:
                    break
        return out

    def world(self, g: int, pose: np.ndarray) -> np.ndarray:
        """(4, 4) world tcp transform of grasp ``g`` with the object at ``pose``."""
        return pose_to_matrix(pose) @ np.asarray(self.grasps.tcp[g])

    def width(self, g: int) -> float:
        return float(self.grasps.width[g])


def solve_es(problem: Problem, config: SolverConfig = SolverConfig()) -> Plan:
    """The Exhaustive Solver: every candidate pose and grasp pair, real planning, minimum cost."""
    t0 = time.perf_counter()
    seq_cfg = replace(
        config.sequence,
        planner=PlannerConfig(
            planner=config.planner, time_limit=config.transit_time_limit, seed=config.seed
        ),
    )
    sq = Sequencer(problem, seq_cfg)
    table = GraspTable(sq, seq_cfg.max_grasp_width)
    cands = candidate_poses(
        problem.obj,
        problem.start_pose,
        problem.goal_pose,
        problem.table.height,
        m=config.m,
        n=config.n,
        seed=config.seed,
    )
    goal_k = len(cands) - 1
    m_start = table.mask("start", problem.start_pose)
    m_goal = table.mask(goal_k, problem.goal_pose)
    best = None
    anytime: list[list[float]] = []
    first = None
    n_seq = 0
    reasons: dict[str, int] = {}
    # Per candidate: best real cost found (None: none feasible) and whether all its pairs were tried.
    cand_cost: list = [None] * len(cands)
    cand_done = [False] * len(cands)
    out_of_time = False
    order = [goal_k] + list(range(goal_k))  # the direct sequence first
    for k in order:
        if out_of_time:
            break
        pose = cands[k]
        m_pose = m_goal if k == goal_k else table.mask(k, pose)
        g0s = table.top(m_start & m_pose, config.max_grasps, (problem.start_pose, pose))
        gis = (
            [None]
            if k == goal_k
            else table.top(m_pose & m_goal, config.max_grasps, (pose, problem.goal_pose))
        )
        for g0 in g0s:
            for gi in gis:
                if time.perf_counter() - t0 > config.budget:
                    out_of_time = True
                    break
                t_g0 = table.world(g0, problem.start_pose)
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
                    reasons[res.reason] = reasons.get(res.reason, 0) + 1
            if out_of_time:
                break
        cand_done[k] = not out_of_time
    elapsed = time.perf_counter() - t0
    stats = {
        "n_candidates": len(cands),
        "n_grasps": int(len(table.grasps.width)),
        "n_usable_at_start": int(m_start.sum()),
        "n_usable_at_goal": int(m_goal.sum()),
        "n_sequences": n_seq,
        "n_segments": sq.n_segments_planned,
        "n_transits": sq.n_transits,
        "budget_exhausted": out_of_time,
        "failures": reasons,
        "candidate_costs": cand_cost,
        "candidate_done": cand_done,
    }
    if best is None:
        why = (
            "time budget exhausted before any feasible sequence"
            if out_of_time
            else "no feasible sequence"
        )
        detail = ", ".join(
            f"{v}x {k}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1])[:3]
        )
        if not n_seq:
            detail = "no collision-free grasp at the start and goal poses"
        return Plan(
            status="no_solution",
            start_pose=problem.start_pose,
            goal_pose=problem.goal_pose,
            reason=f"{why} ({n_seq} sequences tried{': ' + detail if detail else ''})",
            time_s=elapsed,
            solver="es",
            stats=stats,
        )
    stats["segment_costs"] = best.segment_costs
    return Plan(
        status="solved",
        start_pose=problem.start_pose,
        goal_pose=problem.goal_pose,
        steps=tuple(best.steps),
        reorientation_poses=best.reorientation_poses,
        cost=best.cost,
        time_s=elapsed,
        first_solution_s=first,
        anytime=np.asarray(anytime),
        solver="es",
        stats=stats,
    )


SOLVERS = {"es": solve_es}
"""Solvers by name."""


def solve(problem: Problem, name: str = "es", config: SolverConfig = SolverConfig()) -> Plan:
    """Run the solver ``name`` (see :data:`SOLVERS`)."""
    if name not in SOLVERS:
        raise InvalidConfig(f"solver {name!r} is unknown; valid solvers: {sorted(SOLVERS)}")
    return SOLVERS[name](problem, config)
