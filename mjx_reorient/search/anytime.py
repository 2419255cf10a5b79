"""The anytime prioritized solver (the paper's Sec. III), with multi-step chains beyond it.

Order of work, all inside the wall-clock budget ``config.budget`` measured from the call:

1. *Setup*: the scene's sequencer, the object's grasps, the candidate poses
   (:func:`~mjx_reorient.world.placements.candidate_poses`, goal last) and the RPP's Q-value of
   each (``model.rpp_q``; a model without an RPP: the direct sequence first, then the candidates
   in their own order). With ``direct_first`` (default) the direct sequence is tried before the
   RPP runs (its forward pass takes seconds on a CPU) and the RPP runs only if that fails.
2. *First pass* (a feasible plan early): candidates in that order; for each, its single-step
   grasp pairs (the direct sequence's grasps for the goal row; the grasp table's selection, as
   ES) are priced with ONE batched PCE call and its ``tries_per_candidate`` cheapest chains not
   known to fail are planned for real (with ``skip_predicted_failures``, only those with no
   segment predicted ``>= fail_threshold``), then the next candidate. The first feasible plan
   ends the pass.
3. *Improvement*: every chain not yet planned, cheapest estimate first, where a chain's estimate
   is ``10 * sum(m)`` over its segments, ``m`` the real cost of a segment already planned (its
   failure makes the chain infeasible) and the PCE's prediction otherwise. **Pruning rule**: once
   a plan of real cost ``C`` exists, a chain whose estimate is at least ``(1 + prune_slack) * C``
   is not planned (the PCE says it will not beat ``C``; real costs of shared segments only sharpen
   the estimate). The search ends when no chain is left or the budget runs out.
4. *Multi-step* (``max_depth >= 2``): if the first pass found no plan, chains through two (up to
   ``max_depth``) distinct intermediate candidates (the best ``multi_candidates``, best-ranked
   tuples first) are priced ``multi_batch`` tuples at a time before each choice, for as long as
   there is no plan, and join the improvement queue, so they are planned when the PCE (and the
   real failures so far) rank them above the remaining single-step chains.

New work starts only until 95% of the budget: a segment not planned yet, or a grasp step (a pose's
hand filter, a grasp selection with IK), is not started when less than half its median duration
remains, and each OMPL call gets at most the remaining time. ``KeyboardInterrupt`` (Ctrl-C) ends
the search with the best plan so far. Each improvement is recorded in the plan's ``anytime`` trace
``[t_s, cost]`` and handed to ``on_improvement(plan)``.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import replace

import numpy as np

from mjx_reorient.motion.grasp_table import GraspTable
from mjx_reorient.motion.plan import Plan
from mjx_reorient.motion.planning import PlannerConfig
from mjx_reorient.motion.rest_contact import clutter_clearance
from mjx_reorient.motion.sequence import Sequencer
from mjx_reorient.search import lazy_pce, rest_screen
from mjx_reorient.search.candidates import CandidateConfig, grasp_candidates
from mjx_reorient.search.chains import ChainBook, OutOfTime
from mjx_reorient.search.interrupt import interrupt_flag
from mjx_reorient.search.model import get_model
from mjx_reorient.search.solvers import SolverConfig
from mjx_reorient.search.verdicts import Verdict, no_plan_verdict
from mjx_reorient.world.placements import candidate_poses
from mjx_reorient.world.problem import Problem

__all__ = ["Search", "solve_anytime"]


class Search:
    """What the prioritized solvers share: setup, the chain book, the best plan and its trace.

    Args:
        problem: the problem.
        config: solver settings.
        model: the learned model (see :func:`~mjx_reorient.search.model.get_model`).
        name: solver name written into the plans.
        on_improvement: called with each better plan.
    """

    def __init__(self, problem: Problem, config: SolverConfig, model, name: str, on_improvement):
        self.t0 = time.perf_counter()
        # New work starts only until 95% of the budget; the rest absorbs the segment in flight.
        self.deadline = self.t0 + 0.95 * config.budget
        self.problem, self.config, self.name = problem, config, name
        self.on_improvement = on_improvement
        self.model = get_model(model)
        t = time.perf_counter()
        seq_cfg = replace(
            config.sequence,
            planner=PlannerConfig(
                planner=config.planner, time_limit=config.transit_time_limit, seed=config.seed
            ),
        )
        self.sq = Sequencer(problem, seq_cfg)
        self.table = GraspTable(
            self.sq,
            seq_cfg.max_grasp_width,
            getattr(config, "grasps", None),
            batched=config.prefilter,
        )
        self.cands = candidate_poses(
            problem.obj,
            problem.start_pose,
            problem.goal_pose,
            problem.table.height,
            m=config.m,
            n=config.n,
            seed=config.seed,
        )
        self.grasp_cands = None  # the grasp-aware set, built after the direct sequence's try
        self.n_rows = len(self.cands) - 1  # candidate rows in use besides the goal
        if config.priority.candidates == "grasp":
            # The goal's row is fixed now (segment keys name it); the other rows are filled by
            # :meth:`ensure_candidates` only when the direct sequence did not do.
            self.paper = self.cands[:-1]
            self.cands = np.repeat(self.cands[-1:], config.priority.n_candidates + 1, axis=0)
            self.n_rows = 0
        self.goal_k = len(self.cands) - 1
        self.book = ChainBook(self.sq, self.table, self.cands, self.model)
        self.timing = {"setup_s": time.perf_counter() - t}
        self.cand_q: np.ndarray | None = None  # RPP Q-value of each candidate row (K,)
        self.best = None
        self.best_depth = None
        self.first = None
        self.trace: list[list[float]] = []
        self.tried = np.zeros(0, bool)
        self.n_planned = 0
        self.n_screened = 0  # chains the pre-filter showed to fail outside a transit
        self.reasons: dict[str, int] = {}
        self.out_of_time = False
        self.interrupted = False
        self._masked: set = set()
        self._shared: dict = {}
        self._step_times: list[float] = []
        self.kinds: dict[str, int] = {}  # why pose pairs gave no grasps (table.top's kinds)

    def ensure_candidates(self) -> None:
        """Build the grasp-aware candidates into the rows before the goal (once)."""
        pc = self.config.priority
        if pc.candidates != "grasp" or self.grasp_cands is not None:
            return
        self._timed_step()
        t = time.perf_counter()
        gc = grasp_candidates(
            self.problem,
            self.table,
            self.goal_k,
            self.paper,
            CandidateConfig(n_candidates=pc.n_candidates),
            max_depth=pc.max_depth,
            long_depth=pc.long_depth,
            deadline=self.deadline,
        )
        self.grasp_cands = gc
        self.n_rows = len(gc.poses)
        self.cands[: self.n_rows] = gc.poses
        self.timing["candidates_s"] = time.perf_counter() - t
        self.timing["candidate_kinds"] = {
            k: gc.kind.count(k) for k in ("bridge", "chain", "paper") if k in gc.kind
        }

    def rows(self) -> list[int]:
        """Candidate rows in use, the goal last."""
        self.ensure_candidates()
        return [*range(self.n_rows), self.goal_k]

    # --------------------------------------------------------------- grasps

    def mask(self, k) -> np.ndarray:
        """(G,) usable grasps at candidate row ``k`` (or ``"start"``)."""
        key = "start" if k == "start" else int(k)
        if key not in self._masked:
            self._timed_step()
            t = time.perf_counter()
            out = self.table.mask(key, self.book.pose(k))
            self._step_times.append(time.perf_counter() - t)
            self._masked.add(key)
            return out
        return self.table.mask(key, self.book.pose(k))

    def shared_grasps(self, a, b, n: int) -> list[int]:
        """The ``n`` best grasps usable with the object at both ``a`` and ``b`` (candidate rows
        or ``"start"``), with collision-free IK at each, mutually apart: the grasp table's own
        selection, the one ES plans with."""
        key = (a, b, n)
        if key not in self._shared:
            ka, kb = ("start" if a == "start" else int(a)), ("start" if b == "start" else int(b))
            self.mask(a), self.mask(b)  # registers both poses with the table
            self._timed_step()
            t = time.perf_counter()
            rows, why = self.table.top([ka, kb], n, self.deadline)
            if why == "out_of_time":
                raise OutOfTime
            if why:
                self.kinds[why] = self.kinds.get(why, 0) + 1
            self._shared[key] = list(rows)
            self._step_times.append(time.perf_counter() - t)
        return self._shared[key]

    def single_chains(self, k: int) -> list:
        """Chains of candidate row ``k``: the direct sequence's grasps for the goal row, else the
        grasp pairs ``(g_0, g_I)`` of a single reorientation at ``k``."""
        n = self.config.priority.grasps_per_pose
        g0s = self.shared_grasps("start", k, n)
        if k == self.goal_k:
            return [((), (g0,)) for g0 in g0s]
        gis = self.shared_grasps(k, self.goal_k, n) if g0s else []
        return [((k,), (g0, gi)) for g0 in g0s for gi in gis]

    def multi_tuples(self, order: np.ndarray):
        """Candidate tuples ``(k_1, .., k_d)`` for chains of ``d = 2 .. max_depth`` distinct
        intermediate poses among the best ``multi_candidates`` of ``order``, the best ranked
        first (by the sum of their ranks)."""
        pc = self.config.priority
        if self.grasp_cands is not None:  # chains through the graph of shared grasps first
            deepest = max(pc.max_depth, pc.long_depth)
            yield from (ks for ks in self.grasp_cands.chains if len(ks) <= deepest)
        rows = [int(k) for k in order if k != self.goal_k][: pc.multi_candidates]
        rank = {k: i for i, k in enumerate(rows)}
        for depth in range(2, pc.max_depth + 1):
            tuples = list(itertools.permutations(rows, depth))
            yield from sorted(tuples, key=lambda ks: sum(rank[k] for k in ks))

    def multi_chains(self, ks: tuple[int, ...]) -> list:
        """Chains through the intermediate candidates ``ks``, with the ``multi_grasps`` best
        grasps usable on both sides of each placement."""
        n = self.config.priority.multi_grasps
        path = ["start", *ks, self.goal_k]
        sets = []
        for a, b in itertools.pairwise(path):
            sets.append(self.shared_grasps(a, b, n))
            if not sets[-1]:
                return []
        return [(tuple(ks), gs) for gs in itertools.product(*sets)]

    def chains_by_candidate(self) -> dict[int, np.ndarray]:
        """Indices of the single-step (and direct) chains in the book, by candidate row."""
        out: dict[int, list[int]] = {}
        for c, (ks, _) in enumerate(self.book.chains):
            if len(ks) <= 1:
                out.setdefault(ks[0] if ks else self.goal_k, []).append(c)
        return {k: np.asarray(v, int) for k, v in out.items()}

    def add(self, chains) -> None:
        self.book.add(chains)
        self.tried = np.concatenate([self.tried, np.zeros(len(chains), bool)])

    # ------------------------------------------------------------- planning

    def try_chain(self, c: int) -> bool:
        """Plan chain ``c`` for real; record an improvement. Raises OutOfTime, and
        KeyboardInterrupt once a Ctrl-C was seen (:mod:`~mjx_reorient.search.interrupt`)."""
        if self.interrupted:
            raise KeyboardInterrupt
        self.tried[c] = True
        if self.config.prefilter and self._screened_out(c):
            return False
        res = self.book.plan(c, self.deadline)
        self.n_planned += 1
        if not res.success:
            self.reasons[res.reason] = self.reasons.get(res.reason, 0) + 1
            return False
        if self.best is None or self._score(res) < self._score(self.best):
            self.best = res
            self.best_depth = self.book.depth(c)
            now = time.perf_counter() - self.t0
            self.first = now if self.first is None else self.first
            self.trace.append([now, res.cost])
            if self.on_improvement is not None:
                self.on_improvement(self.plan())
            lazy_pce.upgrade(self)  # a stand-in priced the chains until now (pce_from)
        return True

    def _score(self, res) -> float:
        """What plans are ranked by (``PriorityConfig.objective``): the cost, or the duration
        [s] of the timed trajectory (a few ms, only for feasible plans)."""
        if self.config.priority.objective == "duration":
            from mjx_reorient.errors import InvalidPlan
            from mjx_reorient.motion.trajectory import plan_duration

            try:
                return plan_duration(res.steps, self.sq.q_start)
            except InvalidPlan:  # a waypoint outside the joint limits: never preferred
                return float("inf")
        return res.cost

    def _screened_out(self, c: int) -> bool:
        """Whether chain ``c`` fails outside a transit (the sequencer's exact pre-filter,
        :meth:`~mjx_reorient.motion.sequence.Sequencer.screen`); its failing segment is then
        known to fail (real cost infinite), as if it had been planned."""
        if time.perf_counter() >= self.deadline:
            raise OutOfTime
        b = self.book
        ks, gs = b.chains[c]
        path = ["start", *ks, self.goal_k]
        tcps = [b._world(g, k) for g, k in zip(gs, path, strict=False)]
        widths = [self.table.width(g) for g in gs]
        bad = self.sq.screen([b.pose(k) for k in path], tcps, widths)
        if bad is None and self.config.rest_check:  # the object stays where it is set down
            bad = None if (j := rest_screen.unrest(self, ks)) is None else (j, rest_screen.REASON)
        if bad is None:
            return False
        b.real[b._chain_segs[c][bad[0]]] = np.inf
        self.n_screened += 1
        self.reasons[bad[1]] = self.reasons.get(bad[1], 0) + 1
        return True

    def plan(self) -> Plan:
        """The best plan so far (``no_solution`` when there is none)."""
        elapsed = time.perf_counter() - self.t0
        b = self.book
        stats = {
            "n_candidates": len(self.cands),
            "n_grasps": int(len(self.table.grasps.width)),
            "n_chains": len(b.chains),
            "n_sequences": self.n_planned,
            "n_screened": self.n_screened,
            "n_segments": self.sq.n_segments_planned,
            "n_transits": self.sq.n_transits,
            "n_pce_calls": b.n_pce_calls,
            "pce_s": b.pce_time,
            "budget_exhausted": self.out_of_time,
            "interrupted": self.interrupted,
            "failures": dict(self.reasons),
            **self.timing,
        }
        if self.cand_q is not None:  # shown by `mjx-reorient view` (last row: the goal itself)
            stats["candidates"] = [
                {"pose": self.cands[k].tolist(), "q": float(self.cand_q[k])} for k in self.rows()
            ]
        common = dict(
            start_pose=self.problem.start_pose,
            goal_pose=self.problem.goal_pose,
            time_s=elapsed,
            solver=self.name,
            stats=stats,
        )
        if self.best is None:
            why = (
                "interrupted"
                if self.interrupted
                else "time budget exhausted before any feasible sequence"
                if self.out_of_time
                else "no feasible sequence"
            )
            detail = ", ".join(
                f"{v}x {k}" for k, v in sorted(self.reasons.items(), key=lambda kv: -kv[1])[:3]
            )
            if not self.n_planned and not self.reasons and not self.out_of_time:
                detail = "no grasp usable at both ends of any candidate"
            reason = f"{why} ({self.n_planned} sequences tried{': ' + detail if detail else ''})"
            v = self.verdict()
            stats["verdict"] = v.code
            stats["verdict_detail"] = v.text
            reason = f"{v.code}: {v.text}; {reason}"
            return Plan(status="no_solution", reason=reason, **common)
        stats["segment_costs"] = self.best.segment_costs
        stats["depth"] = self.best_depth
        return Plan(
            status="solved",
            steps=tuple(self.best.steps),
            reorientation_poses=self.best.reorientation_poses,
            cost=self.best.cost,
            first_solution_s=self.first,
            anytime=np.asarray(self.trace),
            **common,
        )

    def verdict(self):
        """Why there is no plan (:func:`~mjx_reorient.search.verdicts.no_plan_verdict`)."""
        n_s = int(self.table.mask("start", self.problem.start_pose).sum())
        n_g = int(self.table.mask(self.goal_k, self.problem.goal_pose).sum())
        gc = self.grasp_cands
        if gc is None and self.config.priority.candidates == "grasp" and n_s and n_g:
            try:  # the proof of impossibility needs the set (the budget may have cut it short)
                self.ensure_candidates()
                gc = self.grasp_cands
            except OutOfTime:
                pass
        touching = None
        for end, pose in (("start", self.problem.start_pose), ("goal", self.problem.goal_pose)):
            dist, item = clutter_clearance(self.sq.checker, pose)
            if dist < 0 and touching is None:
                touching = (end, dist, item)
        v = no_plan_verdict(
            gc.verdict if gc is not None else None,
            n_s,
            n_g,
            self.n_planned,
            self.reasons,
            self.out_of_time,
            self.interrupted,
            touching=touching,
            n_screened=self.n_screened,
        )
        if v.code == "ik_unreachable" and "ik_unreachable" not in self.kinds:
            v = Verdict(
                "no_shared_grasp",
                "no candidate of the set shares a free grasp with both start and goal"
                + (" (the paper's m x n set is not exhaustive)" if gc is None else ""),
            )
        return v

    def candidate_order(self) -> np.ndarray:
        """(K,) candidate rows by decreasing RPP Q-value. A model without an RPP network gives
        the direct sequence (goal row) first, then the candidates in their own order (stable
        placements by probability), the pairs within each still ranked by the PCE."""
        rows = np.asarray(self.rows(), int)
        t = time.perf_counter()
        if getattr(self.model, "has_rpp", True):
            q = self.model.rpp_q(self.problem, self.cands[rows], grasps=self.table.grasps)
            q = np.asarray(q, float).reshape(-1)
            order = rows[np.argsort(-q, kind="stable")]
            self.cand_q = np.full(len(self.cands), np.nan)
            self.cand_q[rows] = q
            self.timing["order"] = "rpp"
        else:
            order = np.array([self.goal_k, *rows[:-1]], int)
            self.timing["order"] = "direct first (no RPP)"
        self.timing["order_s"] = time.perf_counter() - t
        return order

    def _timed_step(self):
        """Raise OutOfTime unless the remaining time fits half a typical grasp step (a pose's
        hand filter or a grasp selection with IK), which cannot be interrupted."""
        remaining = self.deadline - time.perf_counter()
        typical = 0.5 * float(np.median(self._step_times)) if self._step_times else 0.0
        if remaining <= typical:
            raise OutOfTime

    def next_chain(self, prune_slack: float | None) -> int | None:
        """The untried chain of least estimate that may still succeed (and, with a best plan and
        ``prune_slack`` given, is not pruned), or None."""
        est, _ = self.book.estimates()
        ok = ~self.tried & np.isfinite(est)
        if self.best is not None and prune_slack is not None:
            ok &= est < (1.0 + prune_slack) * self.best.cost
        if not ok.any():
            return None
        return int(np.flatnonzero(ok)[np.argmin(est[ok])])


def solve_anytime(
    problem: Problem, config: SolverConfig | None = None, model=None, on_improvement=None
) -> Plan:
    """The anytime prioritized solver (module docstring); returns the best plan found.

    Args:
        problem: the problem.
        config: settings; ``config.priority`` holds the prioritization's.
        model: a ``learn.infer.ReorientModel``, a model directory, or None (``models/default/``).
        on_improvement: called with each better :class:`Plan` as soon as it is found.

    Raises:
        InvalidModel: the model cannot be loaded.
    """
    config = config or SolverConfig()
    s = Search(problem, config, model, "anytime", on_improvement)
    pc = config.priority
    lazy = lazy_pce.begin(s)  # pce_from "first_plan": a constant prices until the first plan
    with interrupt_flag(s):
        _search(s, pc, lazy)
    return s.plan()


def _search(s: Search, pc, lazy: bool) -> None:
    """The passes of :func:`solve_anytime` on ``s`` (its module docstring), until no chain is
    left, the budget ends (``s.out_of_time``) or Ctrl-C (``s.interrupted``)."""
    try:
        fail = pc.fail_threshold
        if fail is None:
            fail = float(getattr(s.book.model, "feasible_threshold", 15.0))
        own_of: dict[int, np.ndarray] = {}

        def visit(k: int) -> None:
            """Price candidate ``k``'s chains (one PCE call) and plan its cheapest few."""
            if k not in own_of:
                first = len(s.book.chains)
                s.add(s.single_chains(k))
                own_of[k] = np.arange(first, len(s.book.chains))
            own = own_of[k]
            tries = 0
            while tries < pc.tries_per_candidate:
                est, maybe = s.book.estimates(fail)
                ok = own[~s.tried[own] & np.isfinite(est[own])]
                if pc.skip_predicted_failures:
                    ok = ok[maybe[ok]]
                screened = s.n_screened
                if not len(ok) or s.try_chain(int(ok[np.argmin(est[ok])])):
                    return
                tries += s.n_screened == screened  # a chain screened out was never planned

        if pc.direct_first:  # needs no Q-value: plan it while the RPP has not run yet
            visit(s.goal_k)
        if s.best is None:
            order = s.candidate_order()
            for k in order:  # first pass: the RPP's order, a few PCE-cheapest pairs each
                if pc.direct_first and int(k) == s.goal_k:
                    continue
                visit(int(k))
                if s.best is not None:
                    break
        else:  # improvements are ranked by estimate alone: the Q-values are not needed
            order = np.array([s.goal_k, *s.rows()[:-1]], int)
        s.timing["first_pass_s"] = time.perf_counter() - s.t0
        if lazy:  # the model's PCE re-prices the known chains; those it says improve go first
            lazy_pce.improve_known(s)
        reached = s.chains_by_candidate()
        rest = [c for k in order if int(k) not in reached for c in s.single_chains(int(k))]
        if rest:
            s.add(rest)
        # Multi-step chains join the queue a few candidate tuples at a time, before each choice,
        # for as long as there is no plan (their grasp selections are the costly part).
        pending = s.multi_tuples(order) if s.best is None else iter(())
        exhausted = s.best is not None
        while True:
            if s.best is None and not exhausted:
                batch = list(itertools.islice(pending, pc.multi_batch))
                exhausted = not batch
                s.add([c for ks in batch for c in s.multi_chains(ks)])
            c = s.next_chain(pc.prune_slack)
            if c is None:
                if s.best is None and not exhausted:
                    continue
                break
            s.try_chain(c)
    except OutOfTime:
        s.out_of_time = True
    except KeyboardInterrupt:
        s.interrupted = True
