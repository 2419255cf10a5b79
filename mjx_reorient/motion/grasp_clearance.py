"""The object-frame grasps' hand-vs-object check in numpy, every candidate at once.

A candidate grasp is a contact pair (the line ``d`` through its midpoint), an approach angle
about the line and a fingertip depth. :class:`~.hand.HandChecker` tests it pose by pose in MuJoCo:
the hand at the grasp with the fingers opening step by step from just before closing to the
approach opening, then ``steps - 1`` poses back along the approach. The hand's collision shapes
are boxes aligned with the tcp frame (palm and two pads, :func:`~.hand.hand_boxes`) and the steps
are never longer than a box (a pad opens by at most its thickness per step; the approach steps
are shorter than a pad, else each step is its own box), so the union of those poses is, per
box, two boxes of the grasp's frame: swept across the fingers' opening, and swept back along the
approach. Each is tested against each convex collision piece, inflated by ``margin``:

1. the piece's extent along the grasp frame's axes against the box (an exact separating axis
   test on the box's three axes, all candidates at once);
2. for the pairs that overlap on all three, the piece's own face normals as separating axes,
   in rounds of one (box, piece) pair per candidate (nearly every pair that overlaps on the
   frame's axes does touch, and one touch settles a candidate), until every candidate is
   settled or out of pairs.

Separating axes along cross products of edges are not tried, so a box and a piece that only
such an axis separates (an edge passing close to an edge) count as touching: the check never
passes a hand that MuJoCo would find in contact (beyond the margin's box-versus-ball corners),
and may drop a few grasps it would keep.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjx_reorient import deadline
from mjx_reorient.motion.hand import HandBoxes

__all__ = ["Pieces", "hand_families", "clear_of_object"]

_PAIR_CHUNK = 64
"""Contact pairs processed per block (bounds memory)."""


@dataclass(frozen=True)
class Pieces:
    """The convex collision pieces, flattened for vectorised tests (``K`` pieces)."""

    vertices: np.ndarray
    """All pieces' vertices, shape (V, 3), [m], piece by piece."""
    starts: np.ndarray
    """First row of each piece in ``vertices``, shape (K,) int."""
    normals: np.ndarray
    """Distinct outward face normals per piece, largest total face area first, padded by
    repeating one, shape (K, F, 3)."""
    extent: np.ndarray
    """Each piece's interval along its own normals, shape (K, F, 2), [m]."""
    centre: np.ndarray
    """Midpoints of those intervals, shape (K, F), float32, [m]."""
    half: np.ndarray
    """Half lengths of those intervals, shape (K, F), float32, [m]."""

    @staticmethod
    def of(hulls) -> Pieces:
        """The pieces of an object's ``hulls`` (trimesh convex meshes)."""
        verts, starts, normals = [], [], []
        row = 0
        for h in hulls:
            v = np.asarray(h.vertices, dtype=float)
            n, inv = np.unique(
                np.round(np.asarray(h.face_normals, dtype=float), 9), axis=0, return_inverse=True
            )
            area = np.bincount(inv.reshape(-1), weights=np.asarray(h.area_faces), minlength=len(n))
            n = n[np.argsort(-area, kind="stable")]  # the largest faces first
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            verts.append(v), starts.append(row), normals.append(n)
            row += len(v)
        f = max(len(n) for n in normals)
        nn = np.stack([np.concatenate([n, np.repeat(n[:1], f - len(n), axis=0)]) for n in normals])
        ext = np.empty(nn.shape[:2] + (2,))
        for k, (v, n) in enumerate(zip(verts, nn, strict=True)):
            proj = n @ v.T
            ext[k, :, 0], ext[k, :, 1] = proj.min(axis=1), proj.max(axis=1)
        return Pieces(
            np.concatenate(verts),
            np.asarray(starts),
            nn,
            ext,
            (0.5 * (ext[..., 0] + ext[..., 1])).astype(np.float32),
            (0.5 * (ext[..., 1] - ext[..., 0])).astype(np.float32),
        )


def hand_families(boxes: HandBoxes, opening, wide, distance: float, steps: int, margin: float):
    """The swept boxes of the hand checks, in the tcp frame, inflated by ``margin``.

    Args:
        boxes: the hand's boxes (tcp frame, axis aligned, fingers sliding along +-y).
        opening, wide: finger joint values [m] just before closing and on the approach, (M,).
        distance, steps: the straight approach's length [m] and its poses (grasp included).
        margin: inflation [m] on every side.

    Returns:
        ``x`` (F, 2), ``y`` (F, M, 2) and ``z`` (F, 2) bounds [m] of F boxes.
    """
    if not np.allclose(boxes.rot, np.eye(3), atol=1e-9) or not np.allclose(
        boxes.slide[:, [0, 2]], 0.0, atol=1e-9
    ):
        raise ValueError("hand boxes are not aligned with the tcp frame")
    opening, wide = np.asarray(opening, float), np.asarray(wide, float)
    backs = np.linspace(0.0, distance, steps)[1:] if steps > 1 and distance > 0 else np.zeros(0)
    xs, ys, zs = [], [], []
    for c, h, s in zip(boxes.centre, boxes.half, boxes.slide[:, 1], strict=True):
        x = (c[0] - h[0] - margin, c[0] + h[0] + margin)
        z = (c[2] - h[2] - margin, c[2] + h[2] + margin)
        lo = c[1] + np.minimum(s * opening, s * wide) - h[1] - margin
        hi = c[1] + np.maximum(s * opening, s * wide) + h[1] + margin
        xs.append(x), ys.append(np.stack([lo, hi], axis=1)), zs.append(z)  # opening at the grasp
        if backs.size == 0:
            continue
        y_open = np.stack([c[1] + s * wide - h[1] - margin, c[1] + s * wide + h[1] + margin], 1)
        gaps = np.diff(np.concatenate([[0.0], backs]))
        if np.all(gaps <= 2.0 * h[2]):
            runs = [(z[0] - backs[-1], z[1] - backs[0])]  # the sweep is one box
        else:
            runs = [(z[0] - b, z[1] - b) for b in backs]
        for r in runs:
            xs.append(x), ys.append(y_open), zs.append(r)
    return np.array(xs), np.stack(ys), np.array(zs)


def clear_of_object(
    pieces: Pieces,
    mid: np.ndarray,
    d: np.ndarray,
    e1: np.ndarray,
    n_angles: int,
    shifts: np.ndarray,
    families,
) -> np.ndarray:
    """Whether every swept box of each candidate misses every piece.

    Args:
        pieces: the object's collision pieces (:meth:`Pieces.of`).
        mid, d, e1: contact-line midpoints, unit lines and the unit reference across each line
            (approach at angle 0), (M, 3); the approach at angle ``phi`` is
            ``z = cos phi e1 + sin phi (d x e1)``, hand y is ``d`` and hand x is ``y x z``.
        n_angles: approaches evenly spaced about each line (``2 pi j / n_angles``).
        shifts: tcp offsets [m] along the approach from the midpoint, one per depth, (D,).
        families: :func:`hand_families` of the pairs (``y`` bounds per pair).

    Returns:
        Boolean (M, n_angles, D): True where the hand misses the object.
    """
    fx, fy, fz = families
    shifts = np.asarray(shifts, float)
    m, a_n, d_n = len(mid), int(n_angles), len(shifts)
    e2 = np.cross(d, e1)
    phi = 2.0 * np.pi * np.arange(a_n) / a_n
    cs, sn = np.cos(phi), np.sin(phi)
    v = pieces.vertices.astype(np.float32)
    cs32, sn32 = cs.astype(np.float32), sn.astype(np.float32)
    starts = pieces.starts
    # Box centres and half sizes in the tcp frame (y per pair; z at shift 0).
    cx, hx = fx.mean(axis=1), 0.5 * (fx[:, 1] - fx[:, 0])
    cz, hz = fz.mean(axis=1), 0.5 * (fz[:, 1] - fz[:, 0])
    hit = np.zeros((m, a_n, d_n), dtype=bool)
    combos = []
    for c0 in range(0, m, _PAIR_CHUNK):
        deadline.check()  # a chunk of pairs is the unit of work (mjx_reorient.deadline)
        sl = slice(c0, min(c0 + _PAIR_CHUNK, m))
        o = mid[sl]
        # Vertex coordinates in each pair's frame (float32: far below the margin's size).
        y, a, b = (
            (q[sl] @ v.T - np.einsum("ij,ij->i", q[sl], o)[:, None]).astype(np.float32)
            for q in (d, e1, e2)
        )  # (m, V)
        x = b[:, None] * cs32[None, :, None] - a[:, None] * sn32[None, :, None]  # (m, A, V)
        z = a[:, None] * cs32[None, :, None] + b[:, None] * sn32[None, :, None]
        ylo, yhi = np.minimum.reduceat(y, starts, axis=1), np.maximum.reduceat(y, starts, axis=1)
        xlo, xhi = np.minimum.reduceat(x, starts, axis=2), np.maximum.reduceat(x, starts, axis=2)
        zlo, zhi = np.minimum.reduceat(z, starts, axis=2), np.maximum.reduceat(z, starts, axis=2)
        # 1. the box's axes x and y (independent of the depth) and z over every depth
        ov = (xlo[..., None] <= fx[:, 1]) & (xhi[..., None] >= fx[:, 0])  # (m, A, K, F)
        ov &= (
            (ylo[:, :, None] <= fy[:, sl, 1].T[:, None])
            & (yhi[:, :, None] >= fy[:, sl, 0].T[:, None])
        )[:, None]
        ov &= (zlo[..., None] <= fz[:, 1] + shifts.max()) & (
            zhi[..., None] >= fz[:, 0] + shifts.min()
        )
        i, j, k, f = np.nonzero(ov)
        # Along the frame's z axis each box meets each piece for shifts in [s_lo, s_hi].
        s_lo = zlo[i, j, k] - fz[f, 1]
        s_hi = zhi[i, j, k] - fz[f, 0]
        t = (shifts >= s_lo[:, None]) & (shifts <= s_hi[:, None])  # (C, D)
        keep = t.any(axis=1)
        combos.append((i[keep] + c0, j[keep], k[keep], f[keep], t[keep]))
    gi, j, k, f, touch = (np.concatenate(q) for q in zip(*combos, strict=True))
    if gi.size == 0:
        return np.ones((m, a_n, d_n), dtype=bool)
    # The pairs' frames projected on the piece normals, (M, K, F).
    flat = pieces.normals.reshape(-1, 3).T  # (3, K F)
    shape = (m,) + pieces.normals.shape[:2]
    proj = [(q @ flat).astype(np.float32).reshape(shape) for q in (e1, e2, d, mid)]
    cy = 0.5 * (fy[f, gi, 0] + fy[f, gi, 1])
    hy = 0.5 * (fy[f, gi, 1] - fy[f, gi, 0])
    box = (cs[j], sn[j], cx[f], cy, cz[f], hx[f], hy, hz[f])
    # 2. the pieces' normals, in rounds of one (box, piece) per candidate: nearly every pair
    # that overlaps on the frame's axes touches, and one touch settles a candidate's depths.
    # The combos are in candidate order (np.nonzero is row-major), so each candidate's form
    # one run, walked by a pointer.
    key = gi * a_n + j
    start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    end = np.r_[start[1:], key.size]
    ptr = start.copy()
    active = np.arange(start.size)
    while active.size:
        deadline.check()
        now = ptr[active]
        need = (touch[now] & ~hit[gi[now], j[now]]).any(axis=1)
        test = now[need]
        if test.size:
            more = _touching(proj, pieces, gi[test], k[test], tuple(q[test] for q in box), shifts)
            rows, cols = np.nonzero(touch[test] & more)
            hit[gi[test][rows], j[test][rows], cols] = True
        ptr[active] += 1
        done = hit[gi[now], j[now]].all(axis=1)
        active = active[(ptr[active] < end[active]) & ~done]
    return ~hit


def _touching(proj, pieces: Pieces, i, k, box, shifts) -> np.ndarray:
    """Whether boxes meet pieces along none of the pieces' normals: (C, D), per shift.

    ``proj`` holds the pairs' ``e1``, ``e2``, ``d`` and midpoint projected on every normal, (M,
    K, F); ``box`` the approach angle's cos and sin and the box centre and half sizes (tcp frame,
    at shift 0) per (box, piece) row ``i, k``.
    """
    cs, sn, cx, cy, cz, hx, hy, hz = (np.asarray(q, np.float32)[:, None] for q in box)
    n1, n2, nd, nm = (p[i, k] for p in proj)
    nx = n2 * cs - n1 * sn
    nz = n1 * cs + n2 * sn
    g = nm + cx * nx + cy * nd + cz * nz - pieces.centre[k]
    r = hx * np.abs(nx) + hy * np.abs(nd) + hz * np.abs(nz) + pieces.half[k]
    out = np.empty((len(i), len(shifts)), dtype=bool)
    for t, st in enumerate(np.asarray(shifts, np.float32)):
        out[:, t] = (np.abs(g + st * nz) <= r).all(axis=1)
    return out
