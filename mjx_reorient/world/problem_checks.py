"""The checks of a problem (:mod:`~mjx_reorient.world.problem`): every item rests on the table and
the clutter overlaps nothing.

Resting is judged on the true surface (the object's mesh support points, a box's corners): a
start, goal or clutter pose whose lowest point is within :data:`SNAP_TOL` of the table top is
moved vertically onto it, with one note each; beyond that it is refused. Overlap is a separating
axis test between the convex collision pieces (:func:`validate_problem`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mjx_reorient.errors import InvalidPose, InvalidProblem
from mjx_reorient.geometry import pose_to_matrix

__all__ = ["SNAP_TOL", "SNAP_MIN", "SUPPORT_TOL", "validate_problem", "world_vertices"]

SNAP_TOL = 5e-3
"""Largest gap or penetration in [m] between a pose's lowest point and the table top that is
snapped onto the table; larger ones are refused."""
SNAP_MIN = 1e-6
"""Gaps below this [m] are rounding: left as they are, with no note."""
SUPPORT_TOL = 1e-3
"""Points within this height [m] of the lowest point form the support that must be on the table."""


def world_vertices(obj, pose: np.ndarray) -> np.ndarray:
    """The true surface's support points (V, 3) at ``pose``, in the world frame [m]."""
    t = pose_to_matrix(pose)
    return obj.support @ t[:3, :3].T + t[:3, 3]


_BOX_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)


def _clutter_support(c) -> np.ndarray:
    """Points (V, 3) whose lowest one is the clutter's lowest point, world frame [m]."""
    if c.half_size is not None:
        t = pose_to_matrix(c.pose)
        return (_BOX_CORNERS * np.asarray(c.half_size)) @ t[:3, :3].T + t[:3, 3]
    return world_vertices(c.obj, c.pose)


def _snap_onto_table(
    pose: np.ndarray, support: np.ndarray, table, what: str
) -> tuple[np.ndarray, str | None]:
    """``pose`` moved vertically so the lowest of ``support`` (its world points) is on the table.

    Returns the pose and a note (None if nothing moved).

    Raises:
        InvalidPose: the gap or penetration is over :data:`SNAP_TOL`, or the support lies off the
            table top.
    """
    low = float(support[:, 2].min())
    gap = low - table.height
    within = f"(at most {SNAP_TOL * 1000:.0f} mm is snapped onto the table)"
    if gap > SNAP_TOL:
        raise InvalidPose(f"{what}: floating {gap * 1000:.1f} mm above the table {within}")
    if gap < -SNAP_TOL:
        raise InvalidPose(f"{what}: penetrating the table by {-gap * 1000:.1f} mm {within}")
    base = support[support[:, 2] < low + SUPPORT_TOL, :2]
    if not np.all(table.contains_xy(base)):
        raise InvalidPose(
            f"{what}: not on the table (its support lies outside the table top {table.center} +- {table.half_size})"
        )
    if abs(gap) <= SNAP_MIN:
        return pose, None
    out = np.array(pose, dtype=float)
    out[2] -= gap
    mm = abs(gap) * 1000
    size = f"{mm:.1f}" if mm >= 0.05 else f"{mm:.3f}"
    return out, f"{what}: snapped {size} mm {'down' if gap > 0 else 'up'} onto the table"


@dataclass(frozen=True)
class _Solid:
    """Convex pieces of one item in the world: vertices and candidate separating axes."""

    name: str
    pieces: list[tuple[np.ndarray, np.ndarray]]  # (V, 3) vertices, (F, 3) face normals
    lo: np.ndarray
    hi: np.ndarray


def _solid(name: str, pieces: list[tuple[np.ndarray, np.ndarray]], pose: np.ndarray) -> _Solid:
    t = pose_to_matrix(pose)
    world = [(v @ t[:3, :3].T + t[:3, 3], n @ t[:3, :3].T) for v, n in pieces]
    allv = np.concatenate([v for v, _ in world])
    return _Solid(name, world, allv.min(axis=0), allv.max(axis=0))


def _object_pieces(obj) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(np.asarray(h.vertices), np.asarray(h.face_normals)) for h in obj.hulls]


def _clutter_solid(name: str, c) -> _Solid:
    if c.half_size is not None:
        return _solid(name, [(_BOX_CORNERS * np.asarray(c.half_size), np.eye(3))], c.pose)
    return _solid(name, _object_pieces(c.obj), c.pose)


def _convex_overlap(a, b, tol: float = 1e-3) -> bool:
    """Whether two convex pieces ``(vertices (V, 3), face normals (F, 3))`` overlap by more than
    ``tol`` [m] (separating axis test).

    Candidate axes are the pieces' face normals; that is exact for the separation of convex
    polytopes up to edge-edge cases, which only matter for penetration below ``tol`` here.
    """
    (va, na), (vb, nb) = a, b
    axes = np.concatenate([na, nb])
    pa, pb = va @ axes.T, vb @ axes.T
    separated = (pa.max(axis=0) < pb.min(axis=0) + tol) | (pb.max(axis=0) < pa.min(axis=0) + tol)
    return not bool(separated.any())


def _solids_overlap(a: _Solid, b: _Solid, tol: float = 1e-3) -> bool:
    if np.any(a.hi < b.lo + tol) or np.any(b.hi < a.lo + tol):
        return False
    return any(_convex_overlap(x, y, tol) for x in a.pieces for y in b.pieces)


def validate_problem(problem):
    """Check that start, goal and clutter of ``problem`` (a :class:`~.problem.Problem`) rest on
    the table and that clutter overlaps nothing.

    Resting is judged on the true surface; poses within :data:`SNAP_TOL` of resting are snapped.

    Returns:
        ``problem`` with snapped poses and one note per snap in ``notes`` (the same object if
        nothing moved).

    Raises:
        InvalidPose: a pose floating or penetrating by more than :data:`SNAP_TOL`, or off the table.
        InvalidProblem: clutter overlapping other clutter, the object's start or its goal pose.
    """
    table, obj = problem.table, problem.obj
    notes = list(problem.notes)
    start, note = _snap_onto_table(
        problem.start_pose, world_vertices(obj, problem.start_pose), table, "start_pose"
    )
    notes += [note] if note else []
    goal, note = _snap_onto_table(
        problem.goal_pose, world_vertices(obj, problem.goal_pose), table, "goal_pose"
    )
    notes += [note] if note else []
    clutter = []
    for i, c in enumerate(problem.clutter):
        pose, note = _snap_onto_table(c.pose, _clutter_support(c), table, f"clutter[{i}]")
        notes += [note] if note else []
        clutter.append(c if note is None else dataclasses.replace(c, pose=pose))
    solids = [_clutter_solid(f"clutter[{i}]", c) for i, c in enumerate(clutter)]
    pieces = _object_pieces(obj)
    posed = [
        _solid("the object's start pose", pieces, start),
        _solid("the object's goal pose", pieces, goal),
    ]
    for i, a in enumerate(solids):
        for b in solids[i + 1 :] + posed:
            if _solids_overlap(a, b):
                raise InvalidProblem(f"{a.name} overlaps {b.name}")
    if len(notes) == len(problem.notes):
        return problem
    return dataclasses.replace(
        problem, start_pose=start, goal_pose=goal, clutter=tuple(clutter), notes=tuple(notes)
    )
