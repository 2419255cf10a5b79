"""The seat of a parallel-jaw grasp: whether both flat pads come to lie flat on the object.

The Panda's finger pads are flat and stay parallel. A closing line that crosses two parallel
faces at a slant meets each face at a pad edge, not flat; as the grip builds, the object turns
in the hand by about that angle until both faces lie on the pads (issue 17 item 5, session 8:
novel_dev2's n024_hammer, closing 12.5 deg off square, turned 14 deg at the grasp in physics and
was set down 16 mm / 9.6 deg off its goal). The antipodal quality accepts such lines (they lie
inside the friction cone): the sampler's random rays inside the cone find them, while its
bisector rays cross the same faces square.

:func:`seat_tilt` is the angle between a closing line and the bisector of its two contact
normals: 0 where the line crosses the faces symmetrically (square across parallel faces, along
the bisector across a wedge). :func:`seated` marks the grasps within
``GraspConfig.max_seat_tilt``; with it below ``pi`` (off by default) the grasp table
(:meth:`~.grasp_table.GraspTable.top`) plans with those first and with the others only where no
seated grasp is shared and reachable, so every problem solved before stays solvable.
"""

from __future__ import annotations

import numpy as np

__all__ = ["seat_tilt", "seated"]

_RAY_BACK = 0.001
"""The normal at a contact is found by a ray cast along the closing line from this far [m]
outside it."""


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0))


def seat_tilt(d: np.ndarray, n1: np.ndarray, n2: np.ndarray) -> np.ndarray:
    """(N,) angle [rad] between closing lines ``d`` (unit, from contact 1 into the object to
    contact 2) and the bisector ``n2 - n1`` of the outward contact normals ``n1``, ``n2``
    (N, 3). Opposite normals of zero sum cannot occur on a solid; a zero bisector gives the
    angle between ``d`` and ``n2``."""
    d = np.asarray(d, dtype=float)
    n1 = np.asarray(n1, dtype=float)
    n2 = np.asarray(n2, dtype=float)
    b = n2 - n1
    nb = np.linalg.norm(b, axis=1, keepdims=True)
    b = np.where(nb > 1e-9, b / np.maximum(nb, 1e-12), n2)
    return _angle(d, b)


def seated(mesh, contacts: np.ndarray, max_tilt: float) -> np.ndarray:
    """(G,) bool: grasps with ``contacts`` (G, 2, 3) on ``mesh`` (the object's true surface, in
    the object frame) whose :func:`seat_tilt` is at most ``max_tilt`` [rad]. Normals are the
    faces hit by rays along the closing line from just outside each contact; a pair where a ray
    misses counts as seated (no evidence against it). Computed once per contact pair (the
    grasp frames about one pair share it); ``max_tilt >= pi`` marks every grasp seated."""
    contacts = np.asarray(contacts, dtype=float)
    g = len(contacts)
    if g == 0 or max_tilt >= np.pi:
        return np.ones(g, dtype=bool)
    flat = contacts.reshape(g, 6)
    _, first, inv = np.unique(flat, axis=0, return_index=True, return_inverse=True)
    p1, p2 = flat[first, :3], flat[first, 3:]
    d = p2 - p1
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    p = len(p1)
    origins = np.concatenate([p1 - _RAY_BACK * d, p2 + _RAY_BACK * d])
    face = mesh.ray.intersects_first(origins, np.concatenate([d, -d]))
    normals = np.asarray(mesh.face_normals, dtype=float)[np.maximum(face, 0)]
    ok = (face[:p] >= 0) & (face[p:] >= 0)
    tilt = seat_tilt(d, normals[:p], normals[p:])
    return (~ok | (tilt <= max_tilt))[inv.reshape(-1)]
