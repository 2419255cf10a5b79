"""A wider grasp set for the problems the default one proves impossible (issue 17, session 8).

``no_chain`` is proved over every resting orientation of the object's hull, but only for the grasp
set it was computed with. On the dev sets (``experiments/issue17_s8_probe.py``) three of the ten
``no_chain`` problems have a chain of 2-4 intermediate poses with a denser, looser set: eight
fingertip depths instead of four (the grasps whose pads sit 3 mm or 28 mm past the contact line)
and the quality threshold ``alpha`` 0.3 instead of 0.5 (contacts nearer the friction cone's edge
or farther from the centre of mass). Neither alone bridges any of them; approaches from below or
from the side (``max_approach_up`` 1.0) and 4x the surface samples or 36 approaches per contact
pair add none.

:func:`retry` runs the solver a second time with that set (:func:`fallback_grasps`) when, and
only when, the first run ended with the ``no_chain`` verdict, within what is left of the budget;
the second run, its grasp search included, stops at the first run's deadline (``t0 + budget``:
:func:`~mjx_reorient.deadline.bounded` around it, checked between units of work), so the solve
as a whole keeps to its budget; a problem the default set solves or refuses otherwise is untouched, so its plan and its first-plan
time do not change. When the second run finds no chain either, its ``no_chain`` names the wider
set; when it finds a chain but no plan in time, its own verdict (``budget_exhausted``, ...) says
so: the problem is then no longer claimed impossible. When the budget ends inside the wider set's
grasp search or its candidates (before the second run has a plan or a verdict of its own), the
first run's ``no_chain`` is returned, its text saying that the wider set was cut short
(``stats["grasp_fallback"]["cut_s"]``).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from mjx_reorient.deadline import OutOfTime, bounded
from mjx_reorient.motion.collision import DEFAULT_PADDING
from mjx_reorient.motion.grasp_config import GraspConfig
from mjx_reorient.motion.grasp_table import default_grasp_config
from mjx_reorient.motion.plan import Plan

__all__ = ["FALLBACK_DEPTHS", "FALLBACK_ALPHA", "fallback_grasps", "retry"]

FALLBACK_DEPTHS = (0.003, 0.005, 0.0075, 0.010, 0.015, 0.020, 0.028, 0.035)
"""Fingertip depths past the contact line [m] of the fallback set (default: 5, 10, 20, 35 mm)."""

FALLBACK_ALPHA = 0.3
"""Quality threshold of the fallback set (default 0.5)."""

MIN_LEFT_S = 0.5
"""Budget [s] below which the fallback is not started (the verdict says it was not tried)."""


def fallback_grasps(config) -> GraspConfig:
    """The fallback grasp settings for a :class:`~.solvers.SolverConfig`: its own ``grasps``
    (else the grasp table's defaults: a hand margin 1 mm above the planner's padding, the
    sequence's approach / retreat distance) with :data:`FALLBACK_DEPTHS` and
    :data:`FALLBACK_ALPHA`."""
    base = config.grasps
    if base is None:
        base = default_grasp_config(DEFAULT_PADDING, config.sequence)
    depths = tuple(sorted(set(base.finger_depths) | set(FALLBACK_DEPTHS)))
    return replace(base, finger_depths=depths, alpha=min(base.alpha, FALLBACK_ALPHA))


def _shift(plan: Plan, dt: float) -> Plan:
    """``plan`` with its times counted ``dt`` [s] earlier (from the first run's start)."""
    out = {}
    if plan.time_s is not None:
        out["time_s"] = plan.time_s + dt
    if plan.first_solution_s is not None:
        out["first_solution_s"] = plan.first_solution_s + dt
    if len(plan.anytime):
        out["anytime"] = np.asarray(plan.anytime) + [dt, 0.0]
    return replace(plan, **out)


def retry(plan: Plan, run, config, t0: float, on_improvement=None) -> Plan:
    """``plan``, or the plan of ``run(config')`` with the fallback grasp set when ``plan`` ended
    with ``no_chain`` and ``config.grasp_fallback`` is on.

    Args:
        plan: the first run's plan.
        run: ``(config, on_improvement) -> Plan``, the same solver on the same problem.
        config: the first run's :class:`~.solvers.SolverConfig`.
        t0: ``time.perf_counter()`` at the first run's start (its budget counts from there).
        on_improvement: the caller's callback, handed the second run's plans with their times
            counted from ``t0``.
    """
    stats = plan.stats or {}
    if plan.status == "solved" or stats.get("verdict") != "no_chain":
        return plan
    if not getattr(config, "grasp_fallback", False):
        return plan
    wide = fallback_grasps(config)
    if config.grasps == wide:  # already the wider set
        return plan
    used = time.perf_counter() - t0
    left = config.budget - used
    info = {"first_verdict": "no_chain", "first_s": round(used, 4)}
    if left < MIN_LEFT_S:
        info["tried"] = False
        return _untried(plan, info, f"not tried: {left:.2f} s of the budget left")
    cb = None
    if on_improvement is not None:
        cb = lambda p: on_improvement(_shift(p, used))  # noqa: E731
    try:
        with bounded(t0 + config.budget):
            second = _shift(run(replace(config, grasps=wide, budget=left), cb), used)
    except OutOfTime:  # in the wider set's grasp search or setup, before any plan or verdict
        elapsed = time.perf_counter() - t0
        info.update(tried=True, cut_s=round(elapsed, 4))
        cut = _untried(plan, info, f"cut short by the budget after {left:.2f} s")
        return replace(cut, time_s=elapsed)
    s2 = dict(second.stats or {})
    info.update(tried=True, depths=list(wide.finger_depths), alpha=wide.alpha)
    if (
        second.status != "solved"
        and s2.get("verdict") == "budget_exhausted"
        and "candidates_s" not in s2
    ):  # the budget ended before the wider set's candidates (its chain proof; the anytime
        # solver's stats name their time) were built: the first run's proof is all there is
        elapsed = time.perf_counter() - t0
        info["cut_s"] = round(elapsed, 4)
        cut = _untried(plan, info, f"cut short by the budget after {left:.2f} s")
        return replace(cut, time_s=elapsed)
    s2["grasp_fallback"] = info
    if second.status != "solved" and s2.get("verdict") == "no_chain":
        text = (
            f"{s2.get('verdict_detail', '')}; also with the wider fallback grasp set "
            f"({len(wide.finger_depths)} fingertip depths, quality threshold {wide.alpha})"
        )
        s2["verdict_detail"] = text
        return replace(second, reason=f"no_chain: {text}", stats=s2)
    return replace(second, stats=s2)


def _untried(plan: Plan, info: dict, why: str) -> Plan:
    """The first run's ``no_chain`` ``plan``, its text saying why the wider set gave nothing."""
    stats = plan.stats or {}
    text = f"{stats.get('verdict_detail', '')} (the wider fallback grasp set was {why})"
    return replace(
        plan,
        reason=f"no_chain: {text}",
        stats={**stats, "verdict_detail": text, "grasp_fallback": info},
    )
