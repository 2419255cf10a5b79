"""The solvers' check that the object rests at the goal and at the start (issue 17).

:func:`~mjx_reorient.search.dispatch.solve` settles the object alone at each end in MuJoCo
(:func:`~mjx_reorient.motion.at_rest.settle`, a few tens of ms, cached by mesh and pose):

* **goal**: when the object released at the goal settles outside the tolerance within which
  ``execute`` counts it at its goal (1 cm / 10 deg), no plan can end with the object there: the
  solver refuses at once with the verdict ``goal_not_at_rest`` (``solve`` exit 3, the settled
  pose in ``stats["rest"]``), instead of a plan that passes ``check`` and fails in physics;
* **start**: a real start is at rest by definition, so a start the simulation does not keep says
  that the pose given (or the collision pieces' approximation of the surface) is off by that
  much, not that the task is impossible; the object is wherever it really lies. The solver plans
  from the pose given and warns (``stats["warnings"]``, printed by ``solve``) when it moves more
  than :data:`WARN_POS` / :data:`WARN_ROT`. Refusing would turn a measurement error into
  "impossible"; planning from the settled pose instead would make the plan disagree with the
  problem's start, which ``check`` requires. (novel_dev: n021_bottle's start rolls 9.0 deg and its
  plan succeeds in physics; n035_bottle's rolls 7.5 deg and its set-down then presses 3.2 mm into
  the table, 0.2 mm over the tolerance.)

Goals that move less than the tolerance but more than the warning thresholds are warned about too.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from mjx_reorient.motion.at_rest import TOL, RestResult, settle
from mjx_reorient.motion.plan import Plan

__all__ = ["WARN_POS", "WARN_ROT", "goal_refusal", "with_rest"]

WARN_POS = 2e-3
"""[m] an end whose object alone moves farther than this while settling is warned about ..."""
WARN_ROT = math.radians(3.0)
"""... or turns more than this [rad]."""


def _warn(end: str, r: RestResult) -> str | None:
    if r.pos_drift <= WARN_POS and r.rot_drift <= WARN_ROT:
        return None
    return f"the {end} pose is not at rest in MuJoCo: the object alone placed there {r.describe()}"


def goal_refusal(problem, t0: float) -> tuple[Plan | None, RestResult]:
    """The goal's settle; with it, the ``goal_not_at_rest`` plan when the goal is not at rest
    (``t0``: ``time.perf_counter()`` at the call of ``solve``), else None."""
    r = settle(problem.obj, problem.goal_pose, problem.table.height)
    if r.at_rest():
        return None, r
    text = (
        f"the object alone released at the goal {r.describe()} in MuJoCo (to "
        f"{np.round(r.settled, 4).tolist()}), beyond the {TOL[0] * 1e3:.0f} mm / "
        f"{math.degrees(TOL[1]):.0f} deg within which execution counts it at its goal: no plan "
        "can leave it there"
    )
    plan = Plan(
        status="no_solution",
        start_pose=problem.start_pose,
        goal_pose=problem.goal_pose,
        reason=f"goal_not_at_rest: {text}",
        time_s=time.perf_counter() - t0,
        stats={
            "verdict": "goal_not_at_rest",
            "verdict_detail": text,
            "rest": {"goal": r.as_dict()},
        },
    )
    return plan, r


def with_rest(
    plan: Plan, goal: RestResult, before_s: float, start: RestResult | None = None, after_s=0.0
) -> Plan:
    """``plan`` with the ends' settles and their warnings in its stats, its times counted from
    the call of ``solve`` (``before_s`` / ``after_s``: [s] spent before the solver started /
    after it returned; ``start``: the start's settle, None for a plan handed out while the
    solver still runs)."""
    stats = dict(plan.stats or {})
    stats["rest"] = {"goal": goal.as_dict()}
    warns = [_warn("goal", goal)]
    if start is not None:
        stats["rest"]["start"] = start.as_dict()
        warns.insert(0, _warn("start", start))
    if any(warns):
        stats["warnings"] = [*stats.get("warnings", []), *[w for w in warns if w]]
    stats["rest_check_s"] = round(before_s + after_s, 4)
    shift = {}
    if plan.time_s is not None:
        shift["time_s"] = plan.time_s + before_s + after_s
    if plan.first_solution_s is not None:
        shift["first_solution_s"] = plan.first_solution_s + before_s
    if len(plan.anytime):
        shift["anytime"] = np.asarray(plan.anytime) + [before_s, 0.0]
    return replace(plan, stats=stats, **shift)
