"""How good is a candidate order? ES's reference per candidate, and the RPP's figures beside baselines.

The reference of a problem (:func:`reference`) is ES run to completion on the solver's own
candidate set (``candidate_poses(m, n, seed)``, goal last) and grasp table, with a small grasp
budget per pose so that hundreds of problems fit a CPU session:

* the direct sequence with the ``direct_grasps`` best shared grasps (the solver's 6), stopping at
  the first feasible one: it decides "direct or not";
* when the direct sequence fails, every candidate with the ``cand_grasps`` best grasps on each side
  (``cand_grasps ** 2`` sequences), its cheapest real plan metric, or None when none is feasible.

ES does not need the second part when the direct sequence is feasible (the metrics below only use
it on problems that need a reorientation). References are cached on disk as JSON, keyed by a hash
of the problem, the settings and :data:`REF_VERSION` (:func:`cached_reference`).

:func:`order_metrics` scores candidate orders (rows, the goal row meaning "direct first"):

* ``direct_right``: on all problems, the first choice is the goal row iff the direct sequence is
  feasible;
* ``first_feasible``: on problems that need a reorientation (direct infeasible, some candidate
  feasible), the first choice is a feasible candidate;
* ``first_cand_feasible``: on the same problems, the first reorientation candidate of the order
  (the goal row skipped) is feasible: what the anytime solver, which always tries the direct
  sequence first, gets from the order;
* ``best_in_top3``: on the same problems, ES's cheapest candidate is among the first 3 choices.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from mjx_reorient.motion.grasp_table import GraspTable
from mjx_reorient.motion.planning import PlannerConfig
from mjx_reorient.motion.sequence import Sequencer
from mjx_reorient.search.solvers import SolverConfig
from mjx_reorient.world.problem import Problem

__all__ = [
    "REF_VERSION",
    "RefConfig",
    "reference",
    "cached_reference",
    "problem_key",
    "baseline_orders",
    "order_metrics",
]

REF_VERSION = 1
"""Bumped when :func:`reference` changes what it computes (old cache files are not reused)."""


@dataclass(frozen=True)
class RefConfig:
    """Settings of the ES reference."""

    direct_grasps: int = 6
    """Shared grasps tried for the direct sequence (the solver's ``grasps_per_pose``)."""
    cand_grasps: int = 2
    """Grasps per side of each reorientation candidate (``cand_grasps ** 2`` sequences)."""
    m: int = 5
    """Stable placement normals of the candidate set (the solver's)."""
    n: int = 6
    """Yaws per normal (the solver's)."""
    seed: int = 0
    """Candidate and planner seed (the solver's default)."""


def problem_key(problem: Problem, cfg: RefConfig) -> str:
    """Hex key of a problem and the reference settings (cache file name)."""
    blob = json.dumps(
        {"p": problem.to_dict(), "cfg": asdict(cfg), "v": REF_VERSION}, sort_keys=True, default=str
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def reference(problem: Problem, cfg: RefConfig = RefConfig()) -> dict:
    """ES's reference of ``problem`` (module docstring).

    Returns:
        a JSON-able dict: ``n_candidates`` K (goal last), ``grasp_at_start`` / ``grasp_at_goal``
        (bool: a usable grasp there), ``direct_feasible``, ``direct_cost`` (plan metric or None),
        ``cand_cost`` (K - 1 plan metrics or None; empty when the direct sequence is feasible),
        ``time_s``.
    """
    t0 = time.perf_counter()
    sc = SolverConfig(m=cfg.m, n=cfg.n, seed=cfg.seed)
    seq_cfg = replace(
        sc.sequence,
        planner=PlannerConfig(planner=sc.planner, time_limit=sc.transit_time_limit, seed=cfg.seed),
    )
    sq = Sequencer(problem, seq_cfg)
    table = GraspTable(sq, seq_cfg.max_grasp_width, sc.grasps)
    cands = problem.candidate_poses(
        cfg.m,
        cfg.n,
        cfg.seed,
    )
    goal_k = len(cands) - 1
    out = {
        "n_candidates": len(cands),
        "grasp_at_start": bool(table.mask("start", problem.start_pose).any()),
        "grasp_at_goal": bool(table.mask(goal_k, problem.goal_pose).any()),
        "direct_feasible": False,
        "direct_cost": None,
        "cand_cost": [],
        "n_sequences": 0,
    }
    if not (out["grasp_at_start"] and out["grasp_at_goal"]):
        out["time_s"] = time.perf_counter() - t0
        return out
    t_of = lambda g: table.world(g, problem.start_pose)  # noqa: E731
    g0s, _ = table.top(("start", goal_k), cfg.direct_grasps)
    for g0 in g0s:
        res = sq.sequence(None, goal_k, g0, t_of(g0), table.width(g0))
        out["n_sequences"] += 1
        if res.success:
            out["direct_feasible"], out["direct_cost"] = True, float(res.cost)
            break
    if not out["direct_feasible"]:
        costs = []
        for k in range(goal_k):
            best = None
            if table.mask(k, cands[k]).any():
                g0s, _ = table.top(("start", k), cfg.cand_grasps)
                gis, _ = table.top((k, goal_k), cfg.cand_grasps) if g0s else ([], None)
                for g0 in g0s:
                    for gi in gis:
                        res = sq.sequence(
                            cands[k],
                            k,
                            g0,
                            t_of(g0),
                            table.width(g0),
                            gi,
                            table.world(gi, cands[k]),
                            table.width(gi),
                        )
                        out["n_sequences"] += 1
                        if res.success and (best is None or res.cost < best):
                            best = float(res.cost)
            costs.append(best)
        out["cand_cost"] = costs
    out["time_s"] = time.perf_counter() - t0
    return out


def cached_reference(problem: Problem, cache_dir: str | Path, cfg: RefConfig = RefConfig()) -> dict:
    """:func:`reference`, read from ``cache_dir/<problem_key>.json`` or computed and written there."""
    d = Path(cache_dir)
    path = d / f"{problem_key(problem, cfg)}.json"
    if path.is_file():
        return json.loads(path.read_text())
    ref = reference(problem, cfg)
    d.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(ref))
    tmp.replace(path)
    return ref


def baseline_orders(k: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The trivial candidate orders over ``k`` rows (goal last): ``goal-first`` (the direct
    sequence, then the candidates in their own order), ``placement`` (the candidates by
    stable-placement probability, their own order, the goal last) and ``random``."""
    goal = k - 1
    return {
        "goal-first": np.array([goal, *range(goal)]),
        "placement": np.arange(k),
        "random": rng.permutation(k),
    }


def oracle_order(ref: dict) -> np.ndarray:
    """ES's best first: the goal row when the direct sequence is feasible, else the candidates by
    real cost (infeasible ones last, in their own order)."""
    k = int(ref["n_candidates"])
    if ref["direct_feasible"] or not ref["cand_cost"]:
        return np.array([k - 1, *range(k - 1)])
    c = np.array([np.inf if v is None else v for v in ref["cand_cost"]])
    return np.array([*np.argsort(c, kind="stable"), k - 1])


def order_metrics(orders: list[np.ndarray], refs: list[dict]) -> dict:
    """Scores of one method's orders (one per problem) against the references (module docstring).

    Problems without a usable grasp at the start or the goal are skipped (no order helps them).

    Returns:
        ``{"n", "direct_right", "n_reorient", "first_feasible", "first_cand_feasible",
        "best_in_top3"}``, rates in %.
    """
    dr, ff, fc, top3 = [], [], [], []
    for order, ref in zip(orders, refs, strict=True):
        if not (ref["grasp_at_start"] and ref["grasp_at_goal"]):
            continue
        goal = int(ref["n_candidates"]) - 1
        first = int(order[0])
        dr.append((first == goal) == bool(ref["direct_feasible"]))
        if ref["direct_feasible"]:
            continue
        c = np.array([np.inf if v is None else v for v in ref["cand_cost"]])
        if not np.isfinite(c).any():
            continue  # needs more than one reorientation: not scored
        ff.append(first != goal and np.isfinite(c[first]))
        first_cand = next(int(o) for o in order if int(o) != goal)
        fc.append(bool(np.isfinite(c[first_cand])))
        best = int(np.argmin(c))
        top3.append(best in [int(o) for o in order[:3]])
    pct = lambda v: 100.0 * float(np.mean(v)) if v else float("nan")  # noqa: E731
    return {
        "n": len(dr),
        "direct_right": pct(dr),
        "n_reorient": len(ff),
        "first_feasible": pct(ff),
        "first_cand_feasible": pct(fc),
        "best_in_top3": pct(top3),
    }
