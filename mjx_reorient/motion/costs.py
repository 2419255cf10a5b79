"""The paper's path cost, shared by every planner (OMPL, the batched label planner, ES).

``m(g_i, g_j) = 0.1 * path_len`` when planning succeeds and ``20`` otherwise, where ``path_len``
is the number of waypoints after resampling the joint path at a fixed joint-space interval
:data:`RESAMPLE_STEP` (Euclidean norm over the 7 arm joints, in rad), endpoints included.
A straight 1 rad move therefore has ``path_len = 21`` and cost 2.1. The reported plan metric is
``10 * sum(segment costs)`` (the paper's Table II).

A manipulation segment (:mod:`mjx_reorient.motion.sequence`) is a chain of pieces (retreat,
transit, approach; or lift, transit, set-down, retreat); its cost is :func:`segment_cost`, the
one function the sequencer and the label pipeline (:mod:`mjx_reorient.batch.labels`) both charge.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "RESAMPLE_STEP",
    "FAIL_COST",
    "COST_PER_WAYPOINT",
    "resample_path",
    "path_len",
    "path_cost",
    "join_pieces",
    "segment_cost",
    "plan_metric",
]

RESAMPLE_STEP = 0.05
"""Joint-space interval in [rad] (L2 over the arm joints) at which paths are resampled."""
FAIL_COST = 20.0
"""Cost of a failed planning query (also of an IK failure)."""
COST_PER_WAYPOINT = 0.1
"""Cost per waypoint of a resampled path."""


def resample_path(path: np.ndarray, step: float = RESAMPLE_STEP) -> np.ndarray:
    """Resample a piecewise-linear joint path so consecutive waypoints are at most ``step`` apart.

    Each segment of length ``L`` is split into ``ceil(L / step)`` equal pieces, so the original
    vertices are kept and no two consecutive waypoints are more than ``step`` [rad] apart.

    Args:
        path: (N, D) waypoints, N >= 1.
        step: largest allowed L2 distance in [rad] between consecutive waypoints.

    Returns:
        (M, D) resampled path, M >= N.
    """
    path = np.asarray(path, dtype=float)
    if len(path) < 2:
        return path.copy()
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step - 1e-9)))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    return np.concatenate(out)


def path_len(path: np.ndarray, step: float = RESAMPLE_STEP) -> int:
    """Number of waypoints of ``path`` resampled at ``step`` (endpoints included)."""
    path = np.asarray(path, dtype=float)
    if len(path) < 2:
        return len(path)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    return 1 + int(np.sum(np.maximum(1, np.ceil(seg / step - 1e-9))))


def path_cost(path: np.ndarray | None, step: float = RESAMPLE_STEP) -> float:
    """The paper's ``m``: ``0.1 * path_len`` for a found path, :data:`FAIL_COST` for None."""
    if path is None:
        return FAIL_COST
    return COST_PER_WAYPOINT * path_len(path, step)


def join_pieces(pieces) -> np.ndarray:
    """One joint path (N, 7) of consecutive pieces, each starting where the previous one ends
    (the shared endpoint is kept once)."""
    pieces = [np.asarray(p, dtype=float) for p in pieces]
    if not pieces:
        raise ValueError("join_pieces: no pieces")
    return np.concatenate([pieces[0]] + [p[1:] for p in pieces[1:]])


def segment_cost(pieces) -> float:
    """Cost of a manipulation segment: :func:`path_cost` of its joined pieces (each (N_k, 7)
    [rad]); :data:`FAIL_COST` if any piece is None (an IK, straight-move or transit failure)."""
    pieces = list(pieces)
    if not pieces or any(p is None for p in pieces):
        return FAIL_COST
    return path_cost(join_pieces(pieces))


def plan_metric(segment_costs) -> float:
    """The paper's reported cost ``10 * m(g_cur, g_I^T)``: ten times the sum of segment costs."""
    return 10.0 * float(np.sum(segment_costs))
