"""Reorientation chains: their segments, their PCE prices, and their real planning.

A *chain* moves the object from the start pose ``P_0`` through ``d`` intermediate placements
``P_1 .. P_d`` (candidate rows ``k_1 .. k_d``) to the goal ``P_{d+1}``, with grasps ``g_0 .. g_d``
(``g_j`` holds the object from ``P_j`` to ``P_{j+1}``). ``d = 0`` is the direct sequence, ``d = 1``
the paper's single reorientation, ``d >= 2`` the multi-step extension. Its ``2 (d + 1)`` segments
alternate a free *pick* (``g_cur -> g_0`` first, then ``g_{j-1} -> g_j`` at ``P_j`` after the
release) and a holding *place* (``g_j`` at ``P_j`` -> ``g_j`` at ``P_{j+1}``).

:class:`ChainBook` keeps every distinct segment of the chains it is given once (keyed like
:meth:`mjx_reorient.motion.sequence.Sequencer.sequence`, so the sequencer's segment cache is shared
with ES), prices new segments with ONE batched PCE call, records the real cost of each segment
once planned (``inf`` on failure), and gives every chain's current estimate: the sum over its
segments of the real cost where known, else the PCE's prediction (the paper's ``m``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from mjx_reorient.deadline import OutOfTime  # raised here; named here as before
from mjx_reorient.geometry import pose_to_matrix
from mjx_reorient.motion.costs import FAIL_COST, plan_metric
from mjx_reorient.motion.ik import tcp_pose
from mjx_reorient.motion.plan import Step
from mjx_reorient.motion.sequence import SequenceResult

__all__ = ["PriorityConfig", "OutOfTime", "ChainResult", "ChainBook"]


@dataclass(frozen=True)
class PriorityConfig:
    """Settings of the prioritized solvers (anytime, ESCE) beyond :class:`SolverConfig`'s."""

    grasps_per_pose: int = 6
    """Grasps per pose pair (the grasp table's selection: free hand, collision-free IK at both
    poses, best by quality, mutually apart) from which the grasp pairs are formed and priced."""
    tries_per_candidate: int = 2
    """Anytime, first pass: real plans tried per candidate (in Q order) before the next."""
    fail_threshold: float | None = None
    """A segment predicted at or above this ``m`` counts as predicted to fail; None: the
    model's ``feasible_threshold`` (15 if it has none)."""
    skip_predicted_failures: bool = False
    """First pass: skip the chains with a segment predicted to fail (else they are only tried
    after the candidate's cheaper ones; a PCE trained on other queries may be pessimistic)."""
    prune_slack: float = 1.0
    """After the first plan, a chain is pruned when its estimate (real ``m`` of its planned
    segments plus the PCE's ``m`` of the rest, times 10) is at least ``(1 + prune_slack)``
    times the best real cost: it is not expected to beat it. 1.0 (twice the best) because the
    PCE's errors are large: with 0.1 the runs of BENCHMARKS.md stopped 20-30% above ES's cost."""
    direct_first: bool = True
    """Plan the direct sequence's cheapest chains before the RPP runs (its forward pass takes
    seconds on a CPU, and the direct sequence needs no Q-value); False: the paper's order."""
    max_depth: int = 2
    """Most intermediate poses of a chain (1 = the paper; 2 = two placements)."""
    long_depth: int = 4
    """Grasp-aware candidates only: when no chain of at most ``max_depth`` poses exists through
    the set's bases, the shortest chains through every resting orientation of the hull, up to
    this many poses, are placed and planned (:mod:`~mjx_reorient.search.long_chains`; before,
    the verdict ``chain_too_long``). 0: only ``max_depth``."""
    multi_grasps: int = 3
    """Grasps per placement used for chains of two or more intermediate poses."""
    multi_candidates: int = 12
    """Chains of two or more intermediate poses use the best this many candidates by Q."""
    multi_batch: int = 4
    """Candidate tuples of multi-step chains priced before each choice while there is no plan."""
    candidates: str = "grasp"
    """The reorientation candidates: ``"grasp"``, chosen from the grasps shared with the start
    and the goal (any resting face, yaw and free spot of the table; chains through the graph of
    shared grasps when no single pose bridges; :mod:`mjx_reorient.search.candidates`), or
    ``"paper"``, the paper's ``m x n`` set at the start's x-y (Table II)."""
    n_candidates: int = 30
    """Grasp-aware candidates: rows besides the goal (the paper's ``m * n``)."""
    objective: str = "path_length"
    """What the anytime solver keeps the best plan by: ``"path_length"`` (the paper's cost) or
    ``"duration"`` (seconds of its timed trajectory, ``motion.trajectory.plan_duration``); the
    queue and the pruning stay on the cost."""
    pce_from: str | None = None
    """Anytime: when the model's PCE starts pricing (:mod:`mjx_reorient.search.lazy_pce`):
    ``"start"`` (every chain, the first pass included), or ``"first_plan"``: until the first
    plan, a constant (``--model none``'s order, no feature cost), then the model's PCE re-prices
    the chains already known and those predicted to beat the plan are tried before the rest is
    priced. None: what the model's ``model.json`` says (``solver.pce_from``), else ``"start"``."""

    def __post_init__(self):
        from mjx_reorient.errors import InvalidConfig

        for name in (
            "grasps_per_pose",
            "tries_per_candidate",
            "multi_grasps",
            "multi_candidates",
            "multi_batch",
        ):
            if getattr(self, name) < 1:
                raise InvalidConfig(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.candidates not in ("grasp", "paper"):
            raise InvalidConfig(f"candidates must be 'grasp' or 'paper', got {self.candidates!r}")
        if self.n_candidates < 1:
            raise InvalidConfig(f"n_candidates must be >= 1, got {self.n_candidates}")
        if not 0 <= self.max_depth <= 3:
            raise InvalidConfig(f"max_depth must be in 0..3, got {self.max_depth}")
        if not 0 <= self.long_depth <= 6:
            raise InvalidConfig(f"long_depth must be in 0..6, got {self.long_depth}")
        if self.objective not in ("path_length", "duration"):
            raise InvalidConfig(
                f"objective must be 'path_length' or 'duration', got {self.objective!r}"
            )
        if self.pce_from not in (None, "start", "first_plan"):
            raise InvalidConfig(f"pce_from must be 'start' or 'first_plan', got {self.pce_from!r}")
        if not self.prune_slack >= 0:
            raise InvalidConfig(f"prune_slack must be >= 0, got {self.prune_slack}")


ChainResult = SequenceResult
"""The real planning of one chain: the sequencer's result of a whole sequence, with ``d + 1``
pick/place pairs of segments (``segment_costs`` has ``2 (d + 1)`` entries, failed or unplanned
ones count 20; ``reorientation_poses`` is (d, 7); ``reason`` the first failure, "" on success)."""


class ChainBook:
    """The chains a solver considers, their segments, predicted and real costs.

    Args:
        sequencer: plans the segments (:class:`~mjx_reorient.motion.sequence.Sequencer`).
        table: the grasp table (:class:`~mjx_reorient.motion.grasp_table.GraspTable`).
        candidates: (K, 7) candidate poses, the goal last.
        model: a ``ReorientModel`` (its ``pce`` and ``encoding`` are used), or None: then every
            segment is predicted at 0 (estimates are the real costs known so far).
    """

    def __init__(self, sequencer, table, candidates: np.ndarray, model=None):
        self.sq = sequencer
        self.table = table
        self.problem = sequencer.problem
        self.candidates = np.asarray(candidates, float)
        self.goal_k = len(self.candidates) - 1
        self.model = model
        self.extents = np.asarray(self.problem.obj.mesh.extents, float)
        self.t_cur = tcp_pose(sequencer.scene, sequencer.q_start)
        self._mats = {}
        self._rows: dict = {}
        self._seg_a: list[np.ndarray] = []
        self._seg_b: list[np.ndarray] = []
        self._seg_carry: list[float] = []
        self.pred = np.zeros(0)
        """(R,) PCE-predicted ``m`` of each segment row."""
        self.real = np.zeros(0)
        """(R,) real ``m`` of each planned row (``inf``: failed, ``nan``: not planned)."""
        self.chains: list[tuple[tuple[int, ...], tuple[int, ...]]] = []
        """Each chain as ``(intermediate candidate rows, grasps)``."""
        self._chain_segs: list[list[int]] = []
        self._segs_arr = np.zeros((0, 0), int)
        self.n_pce_calls = 0
        self._seg_times: list[float] = []
        self._base_planner = sequencer.config.planner  # restored after a capped OMPL call
        self.pce_time = 0.0

    # ----------------------------------------------------------------- poses

    def pose(self, k) -> np.ndarray:
        """(7,) object pose of candidate row ``k`` (``"start"`` for the start pose)."""
        return self.problem.start_pose if k == "start" else self.candidates[k]

    def _mat(self, k) -> np.ndarray:
        if k not in self._mats:
            self._mats[k] = pose_to_matrix(self.pose(k))
        return self._mats[k]

    def _world(self, g: int, k) -> np.ndarray:
        return self._mat(k) @ np.asarray(self.table.grasps.tcp[g])

    # -------------------------------------------------------------- segments

    def segment_keys(self, ks: tuple[int, ...], gs: tuple[int, ...]) -> list[tuple]:
        """Cache keys of the chain's segments, in order (those of ``Sequencer.sequence`` for
        ``d <= 1``)."""
        path = ["start", *ks, self.goal_k]
        keys = [("pick", gs[0]), ("place0", gs[0], path[1])]
        for j in range(1, len(ks) + 1):
            if j == 1:
                keys.append(("pick-i", gs[0], path[1], gs[1]))
            else:
                keys.append(("pick-ij", path[j - 1], gs[j - 1], path[j], gs[j]))
            if j == len(ks):
                keys.append(("place-i", path[j], gs[j]))
            else:
                keys.append(("place-ij", path[j], gs[j], path[j + 1]))
        return keys

    def _segment_poses(self, ks, gs):
        """(start tcp, goal tcp, carrying) of each segment, in the order of :meth:`segment_keys`."""
        path = ["start", *ks, self.goal_k]
        out = [(self.t_cur, self._world(gs[0], "start"), 0.0)]
        out.append((self._world(gs[0], "start"), self._world(gs[0], path[1]), 1.0))
        for j in range(1, len(ks) + 1):
            out.append((self._world(gs[j - 1], path[j]), self._world(gs[j], path[j]), 0.0))
            out.append((self._world(gs[j], path[j]), self._world(gs[j], path[j + 1]), 1.0))
        return out

    def add(self, chains) -> np.ndarray:
        """Add chains ``[(ks, gs), ...]`` and price their new segments in one PCE call.

        Returns:
            (C,) indices of the added chains.
        """
        first = len(self.chains)
        n_rows = len(self._seg_carry)
        for ks, gs in chains:
            ks, gs = tuple(int(k) for k in ks), tuple(int(g) for g in gs)
            rows = []
            keys = self.segment_keys(ks, gs)
            poses = None
            for i, key in enumerate(keys):
                if key not in self._rows:
                    if poses is None:
                        poses = self._segment_poses(ks, gs)
                    a, b, carry = poses[i]
                    self._rows[key] = len(self._seg_carry)
                    self._seg_a.append(a)
                    self._seg_b.append(b)
                    self._seg_carry.append(carry)
                rows.append(self._rows[key])
            self.chains.append((ks, gs))
            self._chain_segs.append(rows)
        new = len(self._seg_carry) - n_rows
        pred = self._price(np.arange(n_rows, n_rows + new))
        self.pred = np.concatenate([self.pred, pred])
        self.real = np.concatenate([self.real, np.full(new, np.nan)])
        width = max((len(r) for r in self._chain_segs), default=0)
        arr = np.full((len(self._chain_segs), width), -1, int)
        for i, r in enumerate(self._chain_segs):
            arr[i, : len(r)] = r
        self._segs_arr = arr
        return np.arange(first, len(self.chains))

    def reprice(self, model) -> int:
        """Price every segment not planned yet with ``model``'s PCE (one call) and make it the
        book's model from now on (new segments too). Returns the number of rows priced."""
        self.model = model
        rows = np.flatnonzero(np.isnan(self.real))
        self.pred[rows] = self._price(rows)
        return len(rows)

    def _price(self, rows: np.ndarray) -> np.ndarray:
        """(R,) the book's model's predictions for segment rows ``rows`` in one PCE call (zeros
        without a model or rows)."""
        if not len(rows) or self.model is None:
            return np.zeros(len(rows))
        from mjx_reorient.search.pce_inputs import pce_inputs

        t = time.perf_counter()
        keys = list(self._rows)
        x = pce_inputs(  # the pose encoding, or the scene features of a scene PCE
            self,
            [keys[r] for r in rows],
            np.asarray([self._seg_a[r] for r in rows]),
            np.asarray([self._seg_b[r] for r in rows]),
            np.asarray([self._seg_carry[r] for r in rows]),
        )
        pred = np.asarray(self.model.pce(x), float).reshape(len(rows))
        self.pce_time += time.perf_counter() - t
        self.n_pce_calls += 1
        return pred

    # ------------------------------------------------------------- estimates

    def estimates(self, fail_threshold: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Current estimate of every chain's plan metric and whether it may still succeed.

        Args:
            fail_threshold: a segment not yet planned whose prediction is at or above this ``m``
                counts as predicted to fail (None: predictions never fail).

        Returns:
            ``(metric, maybe)``: (C,) ``10 * sum(m)`` with real costs where known (``inf`` when a
            segment is known to fail), and (C,) bool: no segment known or predicted to fail.
        """
        known = ~np.isnan(self.real)
        m = np.append(np.where(known, self.real, self.pred), 0.0)  # row -1 -> 0
        ok = np.append(
            np.isfinite(m[:-1])
            & (known | (fail_threshold is None) | (self.pred < (fail_threshold or 0.0))),
            True,
        )
        segs = self._segs_arr
        return 10.0 * m[segs].sum(1), ok[segs].all(1)

    def depth(self, c: int) -> int:
        """Number of intermediate poses of chain ``c``."""
        return len(self.chains[c][0])

    # -------------------------------------------------------------- planning

    def _cap_time(self, deadline: float) -> None:
        """Give the next OMPL call at most the remaining time (split over its repair attempts)."""
        remaining = deadline - time.perf_counter()
        # A segment's IK and straight moves are not bounded by the OMPL limit: do not start one
        # that would likely end well past the deadline (half the median segment so far).
        typical = 0.5 * float(np.median(self._seg_times)) if self._seg_times else 0.0
        if remaining <= typical:
            raise OutOfTime
        base = self._base_planner
        tries = 1 + base.max_repairs
        cap = remaining / tries
        if cap < base.time_limit + base.simplify_time:
            planner = replace(
                base,
                time_limit=max(1e-3, min(base.time_limit, 0.8 * cap)),
                simplify_time=max(1e-3, min(base.simplify_time, 0.2 * cap)),
            )
            self.sq.config = replace(self.sq.config, planner=planner)
        elif self.sq.config.planner is not base:
            self.sq.config = replace(self.sq.config, planner=base)

    def plan(self, c: int, deadline: float) -> ChainResult:
        """Plan chain ``c`` for real, segment by segment, stopping at the first failure.

        Raises:
            OutOfTime: the deadline passed before a segment that is not planned yet.
        """
        ks, gs = self.chains[c]
        rows = self._chain_segs[c]
        keys = self.segment_keys(ks, gs)
        path = ["start", *ks, self.goal_k]
        tab, sq = self.table, self.sq
        width = [tab.width(g) for g in gs]
        segs = []
        q = sq.q_start
        for i, key in enumerate(keys):
            j = i // 2  # the grasp in use
            if np.isnan(self.real[rows[i]]):
                self._cap_time(deadline)
            if i % 2 == 0:  # pick g_j at P_j
                k = path[j]
                seg = sq.pick(key, q, self.pose(k), self._world(gs[j], k), retreat=j > 0)
            else:  # place from P_j to P_{j+1}
                k, k_to = path[j], path[j + 1]
                seg = sq.place(
                    key,
                    q,
                    self.pose(k),
                    self._world(gs[j], k),
                    width[j],
                    self.pose(k_to),
                    final_retreat=k_to == self.goal_k,
                )
            if np.isnan(self.real[rows[i]]):
                self._seg_times.append(seg.plan_time)
            self.real[rows[i]] = seg.cost if seg.success else np.inf
            segs.append(seg)
            if not seg.success:
                break
            q = seg.q_end
        n = len(keys)
        costs = [s.cost for s in segs] + [FAIL_COST] * (n - len(segs))
        ok = len(segs) == n and all(s.success for s in segs)
        steps: list[Step] = []
        if ok:
            for i, s in enumerate(segs):
                steps += s.steps
                if i % 2 == 0:
                    steps.append(Step.grasp(width[i // 2]))
        reason = next((s.reason for s in segs if not s.success), "")
        rp = np.asarray([self.pose(k) for k in ks], float).reshape(-1, 7)
        return ChainResult(ok, plan_metric(costs), costs, steps, rp, reason)
