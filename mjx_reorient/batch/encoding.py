"""The Path Cost Estimator's input encoding: one home, numpy only (no JAX import).

A segment the solver plans is priced from the paper's start and goal tcp poses plus what the
segment needs to be predictable: whether the hand carries the object, and the object's size. Both
the label pipeline (:mod:`mjx_reorient.batch.labels`) and the solvers (CPU, no JAX) call
:func:`encode`, so a network trained on the labels sees at solve time exactly what it saw in
training.

Columns of ``encode(start_tcp, goal_tcp, carrying, extents, encoding)`` (float32):

=============  ==============================  ===============================================
encoding       columns                         meaning
=============  ==============================  ===============================================
``"euler"``    0-2, 6-8                        start / goal tcp position x, y, z [m] (world)
(D = 16)       3-5, 9-11                       start / goal extrinsic xyz roll-pitch-yaw [rad],
                                               roll in [0, 2 pi) (continuous for gripper-down)
               12                              carrying: 1.0 if the hand holds the object
               13-15                           object extents [m] (see below)
``"rot6d"``    0-2, 9-11                       start / goal tcp position x, y, z [m]
(D = 22)       3-8, 12-17                      start / goal rotation matrix columns 0 and 1
                                               (``R[:, 0]`` then ``R[:, 1]``)
               18                              carrying
               19-21                           object extents [m]
=============  ==============================  ===============================================

The first 12 (``"euler"``) or 18 (``"rot6d"``) columns are the paper's pose pair input
(:func:`encode_pose_pair`). ``extents`` are the side lengths of the object's axis-aligned bounding
box in its own mesh frame (``trimesh.Trimesh.extents``), in that frame's x, y, z order; a sample
without an object (the paper's random-pose mode, ``--queries random``) has extents 0 and carrying
0. For a free transit the extents still describe the object the hand is about to grasp (it stands
near the goal pose as an obstacle).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from mjx_reorient.errors import InvalidConfig

__all__ = [
    "ENCODINGS",
    "POSE_DIMS",
    "EXTRA_DIMS",
    "input_dim",
    "pose_features",
    "encode_pose_pair",
    "encode",
    "columns",
]

ENCODINGS = ("euler", "rot6d")
"""Pose encodings: ``"euler"`` xyz + roll-pitch-yaw (the paper's, 6 per pose), or ``"rot6d"`` xyz +
the first two columns of the rotation matrix (9 per pose)."""

POSE_DIMS = {"euler": 6, "rot6d": 9}
"""Columns per tcp pose of each encoding."""

EXTRA_DIMS = 4
"""Columns after the pose pair: the carrying flag and the object's extents (3,)."""


def _check_encoding(encoding: str) -> None:
    if encoding not in ENCODINGS:
        raise InvalidConfig(f"encoding: {encoding!r} not known; valid: {list(ENCODINGS)}")


def input_dim(encoding: str = "euler") -> int:
    """Width D of :func:`encode`'s output: 16 (``"euler"``) or 22 (``"rot6d"``).

    Raises:
        InvalidConfig: an unknown encoding.
    """
    _check_encoding(encoding)
    return 2 * POSE_DIMS[encoding] + EXTRA_DIMS


def columns(encoding: str = "euler") -> list[str]:
    """Names of :func:`encode`'s D columns, e.g. ``["start_x", ..., "carrying", "extent_x", ...]``."""
    _check_encoding(encoding)
    rot = (
        ["roll", "pitch", "yaw"]
        if encoding == "euler"
        else [f"r{i}{j}" for j in range(2) for i in range(3)]
    )
    names = []
    for side in ("start", "goal"):
        names += [f"{side}_{a}" for a in ("x", "y", "z")] + [f"{side}_{r}" for r in rot]
    return names + ["carrying", "extent_x", "extent_y", "extent_z"]


def _as_tcp(t, name: str) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 3 or t.shape[1:] != (4, 4):
        raise InvalidConfig(f"{name}: expected (N, 4, 4) homogeneous transforms, got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InvalidConfig(f"{name}: holds NaN or inf")
    return t


def pose_features(tcp: np.ndarray, encoding: str = "euler") -> np.ndarray:
    """Encoding of single tcp poses.

    Args:
        tcp: (N, 4, 4) world-frame tcp transforms, positions in [m].
        encoding: one of :data:`ENCODINGS`.

    Returns:
        (N, 6) ``[x, y, z, roll, pitch, yaw]`` or (N, 9) ``[x, y, z, R[:, 0], R[:, 1]]``, float64.
    """
    _check_encoding(encoding)
    tcp = _as_tcp(tcp, "tcp")
    rmat = tcp[:, :3, :3]
    if encoding == "euler":
        with warnings.catch_warnings():  # gimbal lock: scipy's angles are still a valid encoding
            warnings.simplefilter("ignore", UserWarning)
            r = Rotation.from_matrix(rmat).as_euler("xyz") if len(tcp) else np.zeros((0, 3))
        # Roll in [0, 2 pi): a gripper pointing down has roll ~ pi, which scipy's (-pi, pi]
        # splits into +-pi; wrapped, the cut lies at roll 0 (gripper up), which no segment uses.
        r[:, 0] = np.mod(r[:, 0], 2.0 * np.pi)
    else:
        r = rmat[:, :, :2].transpose(0, 2, 1).reshape(-1, 6)
    return np.concatenate([tcp[:, :3, 3], r], axis=1)


def encode_pose_pair(
    start_tcp: np.ndarray, goal_tcp: np.ndarray, encoding: str = "euler"
) -> np.ndarray:
    """The paper's input: start then goal :func:`pose_features`, (N, 12) or (N, 18) float32."""
    a = pose_features(start_tcp, encoding)
    b = pose_features(goal_tcp, encoding)
    if len(a) != len(b):
        raise InvalidConfig(f"start_tcp has {len(a)} poses but goal_tcp has {len(b)}")
    return np.concatenate([a, b], axis=1).astype(np.float32)


def encode(
    start_tcp: np.ndarray,
    goal_tcp: np.ndarray,
    carrying: np.ndarray,
    extents: np.ndarray,
    encoding: str = "euler",
) -> np.ndarray:
    """The PCE input of N segments (columns in the module docstring).

    Args:
        start_tcp: (N, 4, 4) tcp transform where the segment starts, [m].
        goal_tcp: (N, 4, 4) tcp transform where it ends.
        carrying: (N,) bool, whether the hand holds the object during the segment.
        extents: (N, 3) object bounding-box side lengths in its mesh frame [m] (0 if none).
        encoding: one of :data:`ENCODINGS`.

    Returns:
        (N, :func:`input_dim`) float32.

    Raises:
        InvalidConfig: an unknown encoding, or arrays of wrong shapes, of different lengths, or
            holding NaN / negative extents.
    """
    pair = encode_pose_pair(start_tcp, goal_tcp, encoding)
    n = len(pair)
    carrying = np.asarray(carrying)
    if carrying.shape != (n,):
        raise InvalidConfig(f"carrying: expected shape ({n},), got {carrying.shape}")
    extents = np.asarray(extents, dtype=float)
    if extents.shape != (n, 3):
        raise InvalidConfig(f"extents: expected shape ({n}, 3), got {extents.shape}")
    if not np.all(np.isfinite(extents)) or np.any(extents < 0):
        raise InvalidConfig("extents: must be finite and >= 0 [m]")
    extra = np.concatenate([carrying.astype(np.float32)[:, None], extents], axis=1)
    return np.concatenate([pair, extra.astype(np.float32)], axis=1)
