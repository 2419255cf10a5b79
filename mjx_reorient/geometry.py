"""Rigid-body pose helpers.

A *pose* is a 7-vector ``[x, y, z, qw, qx, qy, qz]``: position in metres and a unit quaternion,
w first (MuJoCo's order). A *transform* is a homogeneous ``(4, 4)`` matrix. All functions accept
leading batch dimensions, e.g. poses of shape ``(B, 7)`` and transforms of shape ``(B, 4, 4)``.
Rotations go through :mod:`scipy.spatial.transform` rather than hand-written quaternion algebra.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from mjx_reorient.errors import InvalidPose

__all__ = [
    "pose_to_matrix",
    "matrix_to_pose",
    "compose",
    "invert",
    "check_pose",
    "rotation_angle",
    "quat_to_matrix",
    "matrix_to_quat",
]

QUAT_TOL = 1e-3
"""Largest accepted deviation of a quaternion's norm from 1 in an input pose."""


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices of w-first quaternions, shape (..., 4) -> (..., 3, 3)."""
    q = np.asarray(quat, dtype=float)
    flat = q.reshape(-1, 4)
    mats = Rotation.from_quat(flat, scalar_first=True).as_matrix()
    return mats.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(mat: np.ndarray) -> np.ndarray:
    """W-first unit quaternions (w >= 0) of rotation matrices, shape (..., 3, 3) -> (..., 4)."""
    m = np.asarray(mat, dtype=float)
    flat = m.reshape(-1, 3, 3)
    q = Rotation.from_matrix(flat).as_quat(scalar_first=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(m.shape[:-2] + (4,))


def pose_to_matrix(pose: np.ndarray) -> np.ndarray:
    """Homogeneous transforms of poses, shape (..., 7) -> (..., 4, 4)."""
    p = np.asarray(pose, dtype=float)
    out = np.zeros(p.shape[:-1] + (4, 4))
    out[..., :3, :3] = quat_to_matrix(p[..., 3:7])
    out[..., :3, 3] = p[..., :3]
    out[..., 3, 3] = 1.0
    return out


def matrix_to_pose(mat: np.ndarray) -> np.ndarray:
    """Poses of homogeneous transforms, shape (..., 4, 4) -> (..., 7)."""
    m = np.asarray(mat, dtype=float)
    return np.concatenate([m[..., :3, 3], matrix_to_quat(m[..., :3, :3])], axis=-1)


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Transform product ``a @ b`` with broadcasting, shapes (..., 4, 4)."""
    return np.matmul(a, b)


def invert(t: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms, shape (..., 4, 4)."""
    t = np.asarray(t, dtype=float)
    out = np.zeros_like(t)
    rt = np.swapaxes(t[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, t[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def rotation_angle(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """Angle in [rad] of the relative rotation between rotation matrices, shapes (..., 3, 3)."""
    rel = np.einsum("...ji,...jk->...ik", ra, rb)
    cos = (np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def check_pose(pose, name: str = "pose") -> np.ndarray:
    """Validate a user-supplied pose and return it as a float array with a normalised quaternion.

    Raises:
        InvalidPose: if it is not 7 finite numbers or its quaternion is not of unit norm.
    """
    try:
        p = np.asarray(pose, dtype=float)
    except (TypeError, ValueError):
        raise InvalidPose(
            f"{name}: expected 7 numbers [x, y, z, qw, qx, qy, qz], got {pose!r}"
        ) from None
    if p.shape != (7,):
        raise InvalidPose(
            f"{name}: expected 7 numbers [x, y, z, qw, qx, qy, qz], got shape {p.shape}"
        )
    if not np.all(np.isfinite(p)):
        raise InvalidPose(f"{name}: contains NaN or infinite values: {p.tolist()}")
    norm = float(np.linalg.norm(p[3:]))
    if abs(norm - 1.0) > QUAT_TOL:
        raise InvalidPose(
            f"{name}: quaternion norm is {norm:.6f}, expected 1 (w-first unit quaternion)"
        )
    p = p.copy()
    p[3:] /= norm
    return p
