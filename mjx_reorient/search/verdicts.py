"""The verdict of a plan without a solution: why there is none (issue 17).

Moved out of :mod:`~mjx_reorient.search.candidates` (which re-exports these names); the
proofs behind the verdicts are :mod:`~mjx_reorient.search.chain_proof` (``no_chain``,
``chain_too_long``), :mod:`~mjx_reorient.motion.rest_contact` (``*_touches_clutter``) and
:mod:`~mjx_reorient.search.rest_verdict` (``goal_not_at_rest``).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["VERDICTS", "Verdict", "no_plan_verdict"]

VERDICTS = (
    "no_grasp_at_start",
    "no_grasp_at_goal",
    "start_touches_clutter",
    "goal_touches_clutter",
    "goal_not_at_rest",
    "no_chain",
    "chain_too_long",
    "no_shared_grasp",
    "ik_unreachable",
    "planning_failed",
    "budget_exhausted",
    "interrupted",
)
"""Verdicts of a plan without a solution (``plan.stats["verdict"]``):

* ``no_grasp_at_start`` / ``no_grasp_at_goal``: no grasp of the object has a free hand at that
  pose (impossible for this hand);
* ``start_touches_clutter`` / ``goal_touches_clutter``: the object resting at that pose
  already penetrates a clutter item; the held object may touch no clutter and the grasp fixes
  it where it rests, so no plan passes ``check`` (impossible as posed); ``goal_not_at_rest``: the
  object alone does not stay at the goal in MuJoCo (:mod:`~mjx_reorient.search.rest_verdict`);
* ``no_chain``: no chain of intermediate resting poses of any length (every resting orientation
  of the hull, any yaw, anywhere on the table) shares grasps between start and goal, by the
  table test alone (:mod:`~mjx_reorient.search.chain_proof`; impossible for this hand and grasp
  set); ``chain_too_long``: the shortest such chain has more than ``long_depth`` poses;
* ``no_shared_grasp``: no candidate of the set shares a grasp with both ends at its real pose
  (clutter included), though the table test allowed one (or the paper's set: proves nothing);
* ``ik_unreachable``: shared grasps exist but the arm reaches none of them where needed;
* ``planning_failed``: every chain tried failed in IK of a set-down or in motion planning;
* ``budget_exhausted``: untried chains left when the budget ran out; ``interrupted``: by the user.
"""


@dataclass(frozen=True)
class Verdict:
    """Why a plan has no solution: ``code`` (one of :data:`VERDICTS`) and one line."""

    code: str
    text: str


def no_plan_verdict(
    proof: Verdict | None,
    n_start: int,
    n_goal: int,
    n_planned: int,
    reasons: dict[str, int],
    out_of_time: bool,
    interrupted: bool,
    touching: tuple[str, float, str] | None = None,
    n_screened: int = 0,
) -> Verdict:
    """The verdict of a search that found no plan (see :data:`VERDICTS`).

    Args:
        proof: the grasp-aware candidates' verdict (``GraspCandidates.verdict``: set when their
            table test proves there is no plan), or None (none, or the paper's set: no proof
            beyond the ends' grasps).
        n_start, n_goal: grasps with a free hand at the start / the goal.
        n_planned: chains planned for real.
        reasons: failure reasons of the planned chains and their counts.
        out_of_time, interrupted: how the search ended.
        touching: ``(end, distance [m], item)`` when the object resting at the start or the goal
            penetrates a clutter item (:func:`~mjx_reorient.motion.rest_contact.clutter_clearance`).
        n_screened: chains the exact pre-filter showed to fail (their reasons are in ``reasons``).
    """
    if n_start == 0 or n_goal == 0:
        end = "start" if n_start == 0 else "goal"
        return Verdict(f"no_grasp_at_{end}", f"no grasp has a free hand at the {end} pose")
    if touching is not None:
        end, dist, item = touching
        return Verdict(
            f"{end}_touches_clutter",
            f"the object resting at the {end} pose penetrates clutter {item!r} "
            f"{-dist * 1000:.2f} mm deep; a held object may touch no clutter and the grasp fixes "
            "it where it rests, so no plan can pass check: impossible as posed",
        )
    if proof is not None:
        return proof
    if interrupted:
        return Verdict("interrupted", "interrupted before a plan was found")
    if out_of_time:
        return Verdict(
            "budget_exhausted",
            f"not found within the budget ({n_planned} chains planned, more untried)",
        )
    if n_planned == 0 and not reasons:
        return Verdict(
            "ik_unreachable",
            "grasps are shared between the poses but the arm reaches none of them where needed",
        )
    top = ", ".join(f"{v}x {k}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1])[:2])
    tried = f"{n_planned} planned, {n_screened} failed the pre-filter" if n_screened else n_planned
    return Verdict("planning_failed", f"every chain tried failed ({tried}: {top})")
