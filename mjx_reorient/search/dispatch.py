"""The solvers by name, and :func:`solve`, the one entry point of the CLI and the experiments.

ES (:mod:`~mjx_reorient.search.solvers`) needs no model; the anytime solver
(:mod:`~mjx_reorient.search.anytime`) and ESCE (:mod:`~mjx_reorient.search.esce`) use the
exported model (:data:`~mjx_reorient.search.model.LEARNED`).
"""

from __future__ import annotations

import time
from dataclasses import replace

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion.at_rest import settle
from mjx_reorient.motion.plan import Plan
from mjx_reorient.search import grasp_fallback
from mjx_reorient.search.anytime import solve_anytime
from mjx_reorient.search.esce import solve_esce
from mjx_reorient.search.model import LEARNED
from mjx_reorient.search.rest_verdict import goal_refusal, with_rest
from mjx_reorient.search.solvers import SolverConfig, solve_es
from mjx_reorient.world.problem import Problem

__all__ = ["SOLVERS", "LEARNED", "solve"]

SOLVERS = {"anytime": solve_anytime, "es": solve_es, "esce": solve_esce}
"""Solvers by name (``anytime`` and ``esce`` need a model)."""


def solve(
    problem: Problem,
    name: str = "es",
    config: SolverConfig | None = None,
    model=None,
    on_improvement=None,
) -> Plan:
    """Run the solver ``name`` (see :data:`SOLVERS`).

    Args:
        problem: the problem.
        name: the solver.
        config: its settings (default :class:`SolverConfig()`).
        model: the learned model (``learn.infer.ReorientModel``) for ``anytime`` / ``esce``;
            None loads ``models/default/`` of the repository.
        on_improvement: called with each better :class:`Plan` as soon as it is found.

    With ``config.rest_check`` (default) the object alone is first settled at the goal in
    MuJoCo: a goal it does not stay at is refused (verdict ``goal_not_at_rest``); a start or goal
    it moves from visibly is warned about in ``stats["warnings"]``
    (:mod:`~mjx_reorient.search.rest_verdict`).
    """
    t0 = time.perf_counter()
    config = SolverConfig() if config is None else config
    if name not in SOLVERS:
        raise InvalidConfig(f"solver {name!r} is unknown; valid solvers: {sorted(SOLVERS)}")
    if not config.rest_check:
        return _run(problem, name, config, model, on_improvement)
    # The object alone settled at the goal (search/rest_verdict.py): refused when it does not
    # stay there; the time counts against the budget and into the plan's times.
    refused, goal = goal_refusal(problem, t0)
    if refused is not None:
        return replace(refused, solver=name)
    before = time.perf_counter() - t0
    if before < config.budget:
        config = replace(config, budget=config.budget - before)
    cb = on_improvement
    if cb is not None:
        cb = lambda p: on_improvement(with_rest(p, goal, before))  # noqa: E731
    plan = _run(problem, name, config, model, cb)
    t1 = time.perf_counter()
    start = settle(problem.obj, problem.start_pose, problem.table.height)
    return with_rest(plan, goal, before, start, time.perf_counter() - t1)


def _run(problem, name, config, model, on_improvement) -> Plan:
    t0 = time.perf_counter()
    plan = _run_once(problem, name, config, model, on_improvement)
    # a no_chain verdict holds for the default grasp set only: the wider one, within the budget
    # left (search/grasp_fallback.py); any other outcome is returned as it is
    rerun = lambda c, cb: _run_once(problem, name, c, model, cb)  # noqa: E731
    return grasp_fallback.retry(plan, rerun, config, t0, on_improvement)


def _run_once(problem, name, config, model, on_improvement) -> Plan:
    if name in LEARNED:
        return SOLVERS[name](problem, config, model=model, on_improvement=on_improvement)
    plan = SOLVERS[name](problem, config)
    if on_improvement is not None and plan.status == "solved":
        on_improvement(plan)
    return plan
