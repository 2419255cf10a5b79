"""Franka's DH chain and the batched damped least squares of :mod:`~mjx_reorient.motion.ik`'s
``"dls"`` solver.

Forward kinematics and the geometric Jacobian come from the DH table of
:mod:`mjx_reorient.world.robot` (which the MJCF is written from), all rows at once;
:func:`dls_run` iterates ``J^T (J J^T + lam)^-1 e`` over every target and start together, joint
limits by clipping, a joint pinned at a limit taken out of the step so the others make up for it.
Nothing here checks a result: :mod:`~.ik` verifies every answer with MuJoCo.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from mjx_reorient.world import robot

__all__ = ["DH_FIXED", "DH_TOOL", "dh_chain", "rotvec", "dls_step", "dls_run"]


def _dh_fixed() -> tuple[np.ndarray, np.ndarray]:
    """Per-joint constant factors ``RotX(alpha) TransX(a)`` (7, 4, 4) and the tool (4, 4)."""
    fixed = np.zeros((7, 4, 4))
    for i in range(7):
        ca, sa = np.cos(robot.DH_ALPHA[i]), np.sin(robot.DH_ALPHA[i])
        fixed[i] = [[1, 0, 0, robot.DH_A[i]], [0, ca, -sa, 0], [0, sa, ca, 0], [0, 0, 0, 1.0]]
    cy, sy = np.cos(robot.HAND_YAW), np.sin(robot.HAND_YAW)
    reach = robot.FLANGE_OFFSET + robot.TCP_OFFSET
    tool = np.array([[cy, -sy, 0, 0], [sy, cy, 0, 0], [0, 0, 1, reach], [0, 0, 0, 1.0]])
    return fixed, tool


DH_FIXED, DH_TOOL = _dh_fixed()


def dh_chain(q: np.ndarray):
    """tcp transforms (N, 4, 4), joint axes (N, 7, 3) and points on them (N, 7, 3), base frame."""
    n = q.shape[0]
    t = np.broadcast_to(np.eye(4), (n, 4, 4))
    axes = np.empty((n, 7, 3))
    points = np.empty((n, 7, 3))
    c, s = np.cos(q), np.sin(q)
    for i in range(7):
        t = t @ DH_FIXED[i]
        axes[:, i] = t[:, :3, 2]
        # Right-multiply by RotZ(q_i) TransZ(d_i) column by column.
        c0, c1 = t[:, :, 0].copy(), t[:, :, 1]
        ci, si = c[:, i, None], s[:, i, None]
        t[:, :, 0] = ci * c0 + si * c1
        t[:, :, 1] = ci * c1 - si * c0
        t[:, :, 3] += robot.DH_D[i] * t[:, :, 2]
        points[:, i] = t[:, :3, 3]
    return t @ DH_TOOL, axes, points


def rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (log map) of rotation matrices (N, 3, 3) -> (N, 3)."""
    cos = np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    ang = np.arccos(cos)
    v = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], 1)
    sin = np.sin(ang)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(ang < 1e-6, 0.5, ang / (2.0 * sin))
    out = scale[:, None] * v
    near_pi = ang > np.pi - 1e-3  # the skew part vanishes there; scipy handles it exactly
    if np.any(near_pi):
        out[near_pi] = Rotation.from_matrix(r[near_pi]).as_rotvec()
    return out


def dls_step(jac: np.ndarray, e: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Damped least-squares joint step ``J^T (J J^T + lam)^-1 e``, shapes (N,6,7),(N,6) -> (N,7)."""
    jjt = jac @ np.swapaxes(jac, 1, 2) + lam
    return np.einsum("nji,nj->ni", jac, np.linalg.solve(jjt, e[..., None])[..., 0])


def dls_run(ctx, q0: np.ndarray, targets: np.ndarray, cfg):
    """Batched DLS from starts ``q0`` (N, 7) towards ``targets`` (N, 4, 4) in the world, for
    ``ctx`` (the model's base frame ``base_inv`` and joint limits ``lower`` / ``upper``, as
    :mod:`~.ik`'s context holds them) and the settings ``cfg`` (an :class:`~.ik.IKConfig`).

    Returns final configurations (N, 7) and iterations used per row (N,).
    """
    tgt = ctx.base_inv @ targets  # into the DH base frame
    q = q0.copy()
    n = q.shape[0]
    iters = np.zeros(n, dtype=int)
    active = np.arange(n)
    ptol, rtol = 0.5 * cfg.pos_tol, 0.5 * cfg.rot_tol
    lam = cfg.damping * np.eye(6)
    for _ in range(cfg.max_iters + 1):
        t, axes, points = dh_chain(q[active])
        tg = tgt[active]
        e_pos = tg[:, :3, 3] - t[:, :3, 3]
        e_rot = rotvec(tg[:, :3, :3] @ np.swapaxes(t[:, :3, :3], 1, 2))
        done = (np.linalg.norm(e_pos, axis=1) < ptol) & (np.linalg.norm(e_rot, axis=1) < rtol)
        keep = ~done & (iters[active] < cfg.max_iters)
        if not np.any(keep):
            break
        active, t, axes, points = active[keep], t[keep], axes[keep], points[keep]
        e = np.concatenate([e_pos[keep], e_rot[keep]], axis=1)
        jac = np.empty((len(active), 6, 7))
        jac[:, :3] = np.swapaxes(np.cross(axes, t[:, None, :3, 3] - points), 1, 2)
        jac[:, 3:] = np.swapaxes(axes, 1, 2)
        dq = dls_step(jac, e, lam)
        # A joint pinned at a limit and pushed further moves nothing: take it out and re-solve,
        # so that the other joints make up for it (clipping alone stalls there).
        qa = q[active]
        pinned = ((qa <= ctx.lower + 1e-6) & (dq < 0)) | ((qa >= ctx.upper - 1e-6) & (dq > 0))
        rows = np.flatnonzero(pinned.any(axis=1))
        if rows.size:
            jac_p = jac[rows] * ~pinned[rows, None, :]
            dq[rows] = dls_step(jac_p, e[rows], lam)
        scale = np.maximum(1.0, np.abs(dq).max(axis=1) / cfg.max_step)
        q[active] = np.clip(q[active] + dq / scale[:, None], ctx.lower, ctx.upper)
        iters[active] += 1
    return q, iters
