"""The solvers by name, and :func:`solve`, the one entry point of the CLI and the experiments.

ES (:mod:`~mjx_reorient.search.solvers`) needs no model; the anytime solver
(:mod:`~mjx_reorient.search.anytime`) and ESCE (:mod:`~mjx_reorient.search.esce`) use the
exported model (:data:`~mjx_reorient.search.model.LEARNED`).
"""

from __future__ import annotations

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion.plan import Plan
from mjx_reorient.search.anytime import solve_anytime
from mjx_reorient.search.esce import solve_esce
from mjx_reorient.search.model import LEARNED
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
    """
    config = SolverConfig() if config is None else config
    if name not in SOLVERS:
        raise InvalidConfig(f"solver {name!r} is unknown; valid solvers: {sorted(SOLVERS)}")
    if name in LEARNED:
        return SOLVERS[name](problem, config, model=model, on_improvement=on_improvement)
    plan = SOLVERS[name](problem, config)
    if on_improvement is not None and plan.status == "solved":
        on_improvement(plan)
    return plan
