"""Distance primitives of the planning kernel (one query; shapes broadcast; pure JAX).

Every function returns a lower bound of the true distance [m] (exact where it says so), so the
kernel built on them never calls a penetrating configuration free.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from mjx_reorient.batch.kernel_geometry import FAR


def _dot(a: jax.Array, b: jax.Array) -> jax.Array:
    """Dot product over the last axis of size 3, written out so XLA fuses it into reductions."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _sdf_box(p: jax.Array, pos: jax.Array, rot: jax.Array, half: jax.Array) -> jax.Array:
    """Exact signed distance of points ``p`` (..., 3) to boxes (..., 3), (..., 3, 3), (..., 3)."""
    rel = p - pos
    local = jnp.stack([_dot(rel, rot[..., :, i]) for i in range(3)], axis=-1)
    q = jnp.abs(local) - half
    outside = jnp.sqrt(jnp.sum(jnp.maximum(q, 0.0) ** 2, axis=-1) + 1e-20)
    outside = jnp.where(jnp.all(q <= 0.0, axis=-1), 0.0, outside)
    inside = jnp.minimum(jnp.max(q, axis=-1), 0.0)
    return outside + inside


PLANE_CHUNK = 16
"""Planes evaluated per step of :func:`_sdf_planes_at`'s scan."""


def _sdf_planes_at(p: jax.Array, planes: jax.Array, idx: jax.Array) -> jax.Array:
    """Lower bound of the signed distance of points ``p`` (N, 3) to polytopes ``planes[idx]``
    (planes (O, P, 4) ``[n, h]``, idx (N,) int): ``max(n . p - h)`` over each one's planes.

    A scan over chunks of :data:`PLANE_CHUNK` planes keeps the running max and gathers one
    chunk per step: no (N, P, 4) copy, and it compiles in seconds, where one fused reduction
    over all planes of a larger version of this term compiled for minutes on an H100 (XLA's
    reduction emitter).
    """
    n_planes = planes.shape[-2]
    n = -(-n_planes // PLANE_CHUNK)
    extra = n * PLANE_CHUNK - n_planes
    if extra:
        filler = jnp.broadcast_to(
            jnp.array([0.0, 0.0, 0.0, FAR], planes.dtype), planes.shape[:-2] + (extra, 4)
        )
        planes = jnp.concatenate([planes, filler], axis=-2)
    chunks = jnp.moveaxis(planes.reshape(planes.shape[0], n, PLANE_CHUNK, 4), 1, 0)
    pb = p[:, None, :]

    def step(acc, pl):
        pl = pl[idx]  # (N, PLANE_CHUNK, 4)
        return jnp.maximum(acc, jnp.max(_dot(pb, pl[..., :3]) - pl[..., 3], axis=-1)), None

    acc, _ = jax.lax.scan(step, jnp.full(p.shape[:-1], -FAR, p.dtype), chunks)
    return acc


NEAR_SPHERE_PAIRS = 16
"""Sphere-polytope pairs per configuration (and per term) refined with the polytope's planes."""
NEAR_BOX_PAIRS = 4
"""Box-polytope pairs per configuration (and per term) refined with the polytope's planes."""


def _refine(lb: jax.Array, k: int, exact: Callable[[jax.Array], jax.Array]) -> jax.Array:
    """Smallest distance over pairs whose lower bounds ``lb`` (any shape) are cheap but loose.

    The ``k`` pairs with the smallest bounds get the tighter bound ``exact(flat_indices)`` (k,);
    every other pair keeps its cheap one, so the result (the min over all) is still a lower
    bound of the true smallest distance: a configuration with more than ``k`` close pairs may be
    called colliding too eagerly, never free wrongly. Masked pairs carry ``FAR``.
    """
    flat = lb.reshape(-1)
    n = flat.shape[0]
    head = min(k, n)
    neg, idx = jax.lax.top_k(-flat, min(k + 1, n))
    best = jnp.maximum(exact(idx[:head]), -neg[:head])
    rest = -neg[head] if n > k else jnp.asarray(FAR, flat.dtype)
    return jnp.minimum(jnp.min(best), rest)


def _box_radius(axes: jax.Array, rot: jax.Array, half: jax.Array) -> jax.Array:
    """Half width of boxes (rot (..., 3, 3), half (..., 3)) along unit ``axes`` (..., A, 3)."""
    return sum(half[..., None, i] * jnp.abs(_dot(axes, rot[..., None, :, i])) for i in range(3))


def _sat_box_box(pa, ra, ha, pb, rb, hb) -> jax.Array:
    """Largest separation of two boxes over the 15 axes of the separating-axis test.

    Exact for overlap (negative: the smallest penetration depth), a lower bound of the distance.
    """
    ra, rb = jnp.broadcast_arrays(ra, rb)
    axes = [ra[..., :, i] for i in range(3)] + [rb[..., :, j] for j in range(3)]
    axes += [jnp.cross(ra[..., :, i], rb[..., :, j]) for i in range(3) for j in range(3)]
    ax = jnp.stack(axes, axis=-2)  # (..., 15, 3)
    norm = jnp.sqrt(_dot(ax, ax))
    ok = norm > 1e-6
    ax = ax / jnp.where(ok, norm, 1.0)[..., None]
    gap = (
        jnp.abs(_dot(ax, (pb - pa)[..., None, :]))
        - _box_radius(ax, ra, ha)
        - _box_radius(ax, rb, hb)
    )
    return jnp.max(jnp.where(ok, gap, -FAR), axis=-1)


def _sat_box_poly(pos, rot, half, planes, verts) -> jax.Array:
    """Separation lower bound of boxes vs polytopes (planes (..., P, 4), verts (..., V, 3)).

    Axes: the polytope's plane normals and the box's three axes (no edge-edge axes).
    """
    n = planes[..., :3]
    gap_p = _dot(n, pos[..., None, :]) - _box_radius(n, rot, half) - planes[..., 3]
    gap_p = jnp.max(gap_p, axis=-1)
    gaps = [gap_p]
    for i in range(3):
        a = rot[..., :, i]
        proj = _dot(verts, a[..., None, :])  # (..., V)
        c = _dot(pos, a)
        gaps.append(
            jnp.maximum(
                jnp.min(proj, -1) - (c + half[..., i]), (c - half[..., i]) - jnp.max(proj, -1)
            )
        )
    return jnp.max(jnp.stack(gaps, axis=-1), axis=-1)


def _sat_poly_poly(pa, va, pb, vb) -> jax.Array:
    """Separation lower bound of two polytopes over both sets of plane normals."""
    gap_a = jnp.min(_dot(vb[..., None, :, :], pa[..., :, None, :3]), -1)
    gap_a = jnp.max(gap_a - pa[..., 3], axis=-1)
    gap_b = jnp.min(_dot(va[..., None, :, :], pb[..., :, None, :3]), -1)
    gap_b = jnp.max(gap_b - pb[..., 3], axis=-1)
    return jnp.maximum(gap_a, gap_b)


def _segment_distance(p1, q1, p2, q2) -> jax.Array:
    """Exact distance between segments ``p1 q1`` and ``p2 q2`` (..., 3) [m].

    Minimizes over the clamped segment parameters in closed form (the classic two-step clamp:
    the lines' closest parameters, clamped, then the other parameter re-solved and clamped).
    """
    d1, d2, w = q1 - p1, q2 - p2, p1 - p2
    a, e = _dot(d1, d1), _dot(d2, d2)
    b, c, f = _dot(d1, d2), _dot(d1, w), _dot(d2, w)
    a_s, e_s = jnp.maximum(a, 1e-12), jnp.maximum(e, 1e-12)
    denom = a * e - b * b
    s = jnp.where(
        denom > 1e-12 * a_s * e_s,
        jnp.clip((b * f - c * e) / jnp.maximum(denom, 1e-30), 0.0, 1.0),
        0.0,
    )
    t = (b * s + f) / e_s
    t_c = jnp.clip(t, 0.0, 1.0)
    s = jnp.where(t != t_c, jnp.clip((b * t_c - c) / a_s, 0.0, 1.0), s)
    diff = (p1 + d1 * s[..., None]) - (p2 + d2 * t_c[..., None])
    return jnp.sqrt(_dot(diff, diff) + 1e-20)


def _move_planes(planes: jax.Array, T: jax.Array) -> jax.Array:
    """Planes (..., P, 4) given in a frame moved by the rigid transform T (4, 4) to the world."""
    n = jnp.einsum("ij,...pj->...pi", T[:3, :3], planes[..., :3])
    return jnp.concatenate([n, (planes[..., 3] + _dot(n, T[:3, 3]))[..., None]], axis=-1)


def _move_points(p: jax.Array, T: jax.Array) -> jax.Array:
    return jnp.einsum("ij,...j->...i", T[:3, :3], p) + T[:3, 3]


def _masked_min(values: jax.Array, mask: jax.Array) -> jax.Array:
    return jnp.min(jnp.where(mask, values, FAR))
