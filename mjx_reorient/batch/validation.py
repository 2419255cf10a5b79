"""Validation of the batched planner's paths: straight lines, dense re-checks, a MuJoCo C audit.

* :func:`straight_stage` (device): start/goal validity and the straight start-goal segment of
  every query, coarsely and then at ``validate_resolution``.
* :func:`validate_stage` (device): every edge of every returned path re-checked at
  ``validate_resolution`` [rad] with the planner's own checker at its own padding (the kernel on
  the GPU), packed into few calls.
* :func:`audit_paths` (host): MuJoCo C (``CollisionChecker``, exact penetration, no padding) on a
  random sample of the returned paths at a finer spacing; its disagreement with the device is
  the figure to report, and every path it finds colliding is a kernel bug to fix.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import jax.numpy as jnp
import numpy as np

from mjx_reorient.batch.edges import check_edges_packed, n_intervals
from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion import costs

__all__ = ["straight_stage", "validate_stage", "dense_path_valid", "AuditReport", "audit_paths"]


def straight_stage(check, cfg, starts, goals, valid, force_rrt):
    """Start/goal validity and straight-line check of every query.

    Returns:
        endpoint_bad (N,) bool, line_free (N,) bool.
    """
    nq = starts.shape[0]
    length = jnp.linalg.norm(goals - starts, axis=1)
    # Coarse first (4x the validation spacing), so that a blocked line costs a quarter of its
    # points; the survivors are then checked at the validation spacing and need no second check.
    n_coarse = n_intervals(length, 4 * cfg.validate_resolution, cfg.check_block // 3)
    a = jnp.concatenate([starts, goals, starts])
    bb = jnp.concatenate([starts, goals, goals])
    n = jnp.concatenate([jnp.ones(nq, jnp.int32), jnp.ones(nq, jnp.int32), n_coarse])
    active = jnp.concatenate([valid, valid, valid & ~force_rrt])
    rows = jnp.tile(jnp.arange(nq, dtype=jnp.int32), 3)
    blocked = check_edges_packed(check, a, bb, n, active, rows, cfg.check_block).reshape(3, nq)
    endpoint_bad = valid & (blocked[0] | blocked[1])
    candidate = valid & ~endpoint_bad & ~blocked[2] & ~force_rrt
    fine_blocked = check_edges_packed(
        check, starts, goals, n_coarse, candidate, rows[:nq], cfg.check_block, skip=4
    )
    return endpoint_bad, candidate & ~fine_blocked


def validate_stage(check, cfg, paths, lengths, ok, line_free):
    """Dense check of every edge of every path in ``ok``; returns (N,) bool, True = valid.

    The free straight lines (``line_free``) were checked at this spacing already and count valid.
    """
    nq, p_max, _ = paths.shape
    a = paths[:, :-1].reshape(-1, 7)
    b = paths[:, 1:].reshape(-1, 7)
    e = jnp.arange(p_max - 1)
    active = (ok[:, None] & (e[None, :] < lengths[:, None] - 1)).reshape(-1)
    n = n_intervals(jnp.linalg.norm(b - a, axis=1), cfg.validate_resolution, cfg.check_block)
    rows = jnp.repeat(jnp.arange(nq, dtype=jnp.int32), p_max - 1)
    blocked = check_edges_packed(check, a, b, n, active, rows, cfg.check_block)
    blocked = blocked.reshape(nq, p_max - 1)
    return (ok & ~blocked.any(axis=1)) | line_free


def dense_path_valid(checker, path: np.ndarray, resolution: float = 0.01) -> bool:
    """Whether every configuration along ``path`` (at most ``resolution`` [rad] apart) is free.

    A host-side reference check (MuJoCo C through ``checker.is_valid_batch``), independent of the
    batched planner: the path is resampled with :func:`costs.resample_path` and checked whole.
    """
    q = costs.resample_path(np.asarray(path, dtype=np.float64), resolution)
    return bool(np.all(checker.is_valid_batch(q)))


@dataclass(frozen=True)
class AuditReport:
    """MuJoCo C's verdict on a random sample of a batched run's paths (:func:`audit_paths`)."""

    n_paths: int
    """Successful paths in the run (the sample's population)."""
    n_audited: int
    """Paths checked."""
    n_invalid: int
    """Audited paths on which MuJoCo C finds a penetration (must be 0)."""
    invalid: list[int] = field(default_factory=list)
    """Query indices of the invalid paths."""
    n_configs: int = 0
    """Configurations MuJoCo C checked."""
    resolution: float = 0.0
    """Spacing [rad] of the audited configurations along each path."""
    seconds: float = 0.0
    """Wall time of the audit [s]."""

    @property
    def disagreement(self) -> float:
        """``n_invalid / n_audited`` (0 for an empty audit)."""
        return self.n_invalid / max(self.n_audited, 1)

    def to_dict(self) -> dict:
        """The fields and the disagreement rate, JSON-ready."""
        return {**asdict(self), "disagreement": self.disagreement}


def audit_paths(
    result,
    checkers,
    n: int = 2000,
    seed: int = 0,
    resolution: float = 0.005,
    scene_id=None,
    attach_T=None,
    carrying=None,
    finger=None,
) -> AuditReport:
    """Check a random sample of a :class:`BatchedPlanResult`'s paths with MuJoCo C.

    Each sampled path is resampled at ``resolution`` [rad] and checked with its scene's
    ``CollisionChecker`` for real penetration (``exact=True``: the device planned with padding,
    so only contacts deeper than zero count), with the query's carried object and fingers.

    Args:
        result: the planner's result (N queries).
        checkers: a ``CollisionChecker`` or a list of them, indexed by ``scene_id``.
        n: paths to audit (all successful ones when fewer).
        seed: seed of the sample.
        resolution: spacing [rad] of the checked configurations, > 0.
        scene_id, attach_T, carrying, finger: the queries' context as given to ``plan``
            ((N,), (N, 4, 4), (N,), (N,) or scalar [m]); default scene 0, hand empty, fingers
            as the checker has them.

    Raises:
        InvalidConfig: a bad ``n`` or ``resolution``, or context arrays of the wrong length.
    """
    import time

    t0 = time.perf_counter()
    if not (isinstance(n, (int, np.integer)) and n >= 0):
        raise InvalidConfig(f"audit: n must be an integer >= 0, got {n!r}")
    if not (np.isfinite(resolution) and resolution > 0):
        raise InvalidConfig(f"audit: resolution must be > 0 rad, got {resolution!r}")
    checkers = list(checkers) if isinstance(checkers, (list, tuple)) else [checkers]
    m = len(result)
    sid = np.zeros(m, np.int64) if scene_id is None else np.asarray(scene_id).reshape(-1)
    carry = np.zeros(m, bool) if carrying is None else np.asarray(carrying, bool).reshape(-1)
    if len(sid) != m or len(carry) != m:
        raise InvalidConfig(f"audit: scene_id / carrying must have {m} entries")
    fing = None if finger is None else np.broadcast_to(np.asarray(finger, float), (m,))
    ok = np.flatnonzero(result.success)
    rng = np.random.default_rng(seed)
    sample = np.sort(rng.choice(ok, size=min(n, len(ok)), replace=False))
    invalid, n_cfg = [], 0
    for i in sample:
        ck = checkers[int(sid[i])]
        q = costs.resample_path(result.path(int(i)), resolution)
        w0 = ck.finger_opening
        w = w0 if fing is None else 2.0 * float(fing[i])
        try:
            if carry[i]:
                ck.set_attached(np.asarray(attach_T[i], float), w)
            else:
                ck.set_finger_opening(w)
            valid = np.asarray(ck.is_valid_batch(q, exact=True), bool)
        finally:
            ck.release(finger_opening=w0)
        n_cfg += len(q)
        if not valid.all():
            invalid.append(int(i))
    return AuditReport(
        n_paths=int(len(ok)),
        n_audited=int(len(sample)),
        n_invalid=len(invalid),
        invalid=invalid,
        n_configs=n_cfg,
        resolution=float(resolution),
        seconds=time.perf_counter() - t0,
    )
