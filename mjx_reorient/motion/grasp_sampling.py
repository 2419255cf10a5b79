"""Antipodal contact pairs and grasp frames in the object frame (the numeric core of the GP).

Two samplers, both pure numpy functions of an object and a :class:`~.grasp_config.GraspConfig`:

* :func:`surface_candidates` (the default, ``GraspConfig.sampler = "surface"``): contact pairs on
  the object's true surface (``obj.mesh``). Rays are cast through the whole mesh from outside; the
  hits are walked in order and the solid's depth counted (entering a face +1, leaving -1), so a
  point buried inside another piece of a concatenated mesh is rejected and the ray's exit from the
  solid (where the depth returns to 0) is the opposite contact, on a cavity's wall too (a mug's
  rim). The rays go through trimesh's Embree engine (every hit of every ray in one call; the
  brute-force :func:`ray_mesh_hits` where ``embreex`` is missing). Pairs are suppressed by a KD
  tree of their midpoints. Each contact pair becomes ``n_approach`` grasp frames evenly spaced
  about the contact line (the whole circle: which of them come from above is decided per pose)
  times every depth in ``finger_depths``; with ``object_check = "boxes"`` those whose hand meets
  the object are dropped here, all at once (:func:`object_clear`, :mod:`~.grasp_clearance`).
* :func:`hull_candidates` (``sampler = "hull"``, the generator before issue 9, kept as the
  baseline): contacts on the convex collision pieces, exact half-space slabs, one depth.

Quality ``h in (0, 1]`` is the friction margin of the worse contact times a penalty on the distance
of the contact line from the centre of mass, times (surface sampler) a small penalty for shallow
fingertip depths.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from mjx_reorient import deadline
from mjx_reorient.motion import grasp_clearance as clearance
from mjx_reorient.motion.hand import hand_boxes
from mjx_reorient.world import robot

__all__ = [
    "ray_mesh_hits",
    "surface_candidates",
    "hull_candidates",
    "contact_pairs_nms",
    "line_basis",
    "object_clear",
]

_EPS = 1e-5
"""Offset in [m] used to tell a surface point's inside from its outside."""

_ORDER_EPS = 1e-6
"""Hits closer than this along a ray [m] count as coincident: entries are walked before exits,
so pieces that touch (an L-shape's leg on its base) are one solid."""

_CHUNK = 2_000_000
"""Ray-triangle pairs per vectorised block (memory bound)."""


def ray_mesh_hits(origins: np.ndarray, dirs: np.ndarray, mesh: trimesh.Trimesh):
    """Every ray-triangle intersection (Moller-Trumbore), vectorised in blocks.

    Args:
        origins, dirs: (R, 3) ray starts and unit directions, [m].
        mesh: the triangles.

    Returns:
        ``t`` (R, T) distance along each ray to each triangle's plane hit (``inf`` where the ray
        misses it or the hit is behind the origin) and ``side`` (R, T) = sign of
        ``normal . dir`` (+1: leaving through an outward face, -1: entering).
    """
    tri = np.asarray(mesh.triangles, dtype=float)
    normals = np.asarray(mesh.face_normals, dtype=float)
    v0 = tri[:, 0]
    e1 = tri[:, 1] - v0
    e2 = tri[:, 2] - v0
    r, t_n = origins.shape[0], tri.shape[0]
    out = np.full((r, t_n), np.inf)
    side = np.sign(dirs @ normals.T)
    step = max(1, _CHUNK // max(t_n, 1))
    for a in range(0, r, step):
        o, d = origins[a : a + step], dirs[a : a + step]
        p = np.cross(d[:, None, :], e2[None])  # (r, T, 3)
        det = np.einsum("tk,rtk->rt", e1, p)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = o[:, None, :] - v0[None]
            u = np.einsum("rtk,rtk->rt", s, p) * inv
            q = np.cross(s, e1[None])
            v = np.einsum("rk,rtk->rt", d, q) * inv
            t = np.einsum("tk,rtk->rt", e2, q) * inv
            hit = (np.abs(det) > 1e-15) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        out[a : a + step] = np.where(hit, t, np.inf)
    return out, side


def _hits_embree(origins: np.ndarray, dirs: np.ndarray, mesh: trimesh.Trimesh):
    """Every hit of each ray, by trimesh's Embree engine: ``t`` (R, H) sorted along each ray
    (``inf`` padding) and the hit faces (R, H) (-1 padding)."""
    tri, ray, loc = mesh.ray.intersects_id(
        origins, dirs, multiple_hits=True, max_hits=64, return_locations=True
    )
    r = len(origins)
    if len(ray) == 0:
        return np.full((r, 1), np.inf), np.full((r, 1), -1)
    t = np.einsum("ij,ij->i", loc - origins[ray], dirs[ray])
    order = np.lexsort((t, ray))
    ray, tri, t = ray[order], tri[order], t[order]
    counts = np.bincount(ray, minlength=r)
    col = np.arange(len(ray)) - (np.cumsum(counts) - counts)[ray]
    out_t = np.full((r, max(int(counts.max()), 1)), np.inf)
    out_f = np.full(out_t.shape, -1, dtype=np.int64)
    out_t[ray, col], out_f[ray, col] = t, tri
    return out_t, out_f


def _surface_exits(mesh: trimesh.Trimesh, points: np.ndarray, dirs: np.ndarray):
    """Where rays entering the solid at surface ``points`` along ``dirs`` leave it again.

    Returns ``width`` (R,) (0 where the point is buried or the walk is inconsistent) and the exit
    face's outward normal (R, 3).
    """
    normals = np.asarray(mesh.face_normals, dtype=float)
    reach = float(np.ptp(np.asarray(mesh.vertices), axis=0).max()) * 2.0 + 0.01
    origins = points - reach * dirs
    if trimesh.ray.has_embree:
        t, faces = _hits_embree(origins, dirs, mesh)
        hit = faces >= 0
        side = np.where(
            hit, np.sign(np.einsum("rhk,rk->rh", normals[np.maximum(faces, 0)], dirs)), 0.0
        )
        t = np.where(hit, t, np.inf)
    else:
        t, side = ray_mesh_hits(origins, dirs, mesh)
        side = np.where(np.isfinite(t), side, 0.0)
        faces = np.broadcast_to(np.arange(t.shape[1]), t.shape)
    key = np.where(np.isfinite(t), t + _ORDER_EPS * side, np.inf)
    order = np.argsort(key, axis=1, kind="stable")
    key = np.take_along_axis(key, order, axis=1)
    t_sorted = np.take_along_axis(t, order, axis=1)
    delta = -np.take_along_axis(side, order, axis=1)  # entering +1, leaving -1
    depth = np.cumsum(delta, axis=1)
    before = key < reach - 5.0 * _ORDER_EPS
    depth_before = np.where(before, delta, 0.0).sum(axis=1)
    after = ~before & np.isfinite(key)
    closes = after & (depth <= 0.5)
    has = closes.any(axis=1)
    first = np.argmax(closes, axis=1)
    rows = np.arange(len(points))
    t_exit = np.take_along_axis(t_sorted, first[:, None], axis=1)[:, 0]
    width = np.where(has & (np.abs(depth_before) < 0.5), t_exit - reach, 0.0)
    face = np.take_along_axis(np.asarray(faces), order, axis=1)[rows, first]
    return np.maximum(width, 0.0), normals[np.maximum(face, 0)]


def _cone_directions(axis: np.ndarray, theta: float, k: int, rng) -> np.ndarray:
    """``k`` unit directions per axis (N, 3): the axis, then uniform in the cone of half angle
    ``theta`` about it; shape (N * k, 3), the k directions of one axis consecutive."""
    n = axis.shape[0]
    out = np.repeat(axis[:, None], k, axis=1)
    if k > 1:
        helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        u = np.cross(axis, helper)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        v = np.cross(axis, u)
        cos_a = rng.uniform(np.cos(theta), 1.0, size=(n, k - 1))
        sin_a = np.sqrt(1.0 - cos_a**2)
        phi = rng.uniform(0.0, 2.0 * np.pi, size=(n, k - 1))
        out[:, 1:] = (
            cos_a[..., None] * axis[:, None]
            + (sin_a * np.cos(phi))[..., None] * u[:, None]
            + (sin_a * np.sin(phi))[..., None] * v[:, None]
        )
    return out.reshape(-1, 3)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0))


def _pair_quality(obj, cfg, p1, p2, d, n1, n2):
    """Friction and centre-of-mass quality of contact pairs, and the friction-cone mask."""
    theta = cfg.cone_half_angle
    worst = np.maximum(_angle(d, -n1), _angle(d, n2))
    mid = 0.5 * (p1 + p2)
    off = np.asarray(obj.com) - mid
    dist_com = np.linalg.norm(off - np.einsum("ij,ij->i", off, d)[:, None] * d, axis=1)
    friction = np.maximum(1.0 - (worst / theta) ** 2, 1e-3)
    quality = friction * (1.0 - cfg.com_weight * np.minimum(dist_com / cfg.com_scale, 1.0))
    return quality, worst < theta


def contact_pairs_nms(mid, d, quality, distance: float, angle: float) -> np.ndarray:
    """Rows of contact pairs kept by greedy suppression in quality order: a pair whose midpoint
    is within ``distance`` [m] of a kept one and whose line is within ``angle`` [rad] (either
    sign) of it is dropped. Returns kept rows, best first."""
    n = len(quality)
    order = np.argsort(-quality, kind="stable")
    if n == 0:
        return np.zeros(0, dtype=int)
    # Neighbours (strictly closer than ``distance``, lines within ``angle``), as CSR rows.
    pairs = cKDTree(mid).query_pairs(np.nextafter(distance, 0.0), output_type="ndarray")
    if len(pairs):
        pairs = pairs[np.abs(np.einsum("ij,ij->i", d[pairs[:, 0]], d[pairs[:, 1]])) > np.cos(angle)]
    src = np.concatenate([pairs[:, 0], pairs[:, 1]])
    dst = np.concatenate([pairs[:, 1], pairs[:, 0]])
    srt = np.argsort(src, kind="stable")
    dst = dst[srt]
    indptr = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=n))])
    suppressed = np.zeros(n, dtype=bool)
    kept: list[int] = []
    for i in order.tolist():
        if suppressed[i]:
            continue
        kept.append(i)
        suppressed[dst[indptr[i] : indptr[i + 1]]] = True
    return np.asarray(kept, dtype=int)


def line_basis(d: np.ndarray) -> np.ndarray:
    """The reference approach across each contact line (N, 3): the object axis most
    perpendicular to the line, made orthogonal to it (so boxes get axis-aligned approaches)."""
    ref = np.eye(3)[np.argmin(np.abs(d), axis=1)]
    e1 = ref - np.einsum("ij,ij->i", ref, d)[:, None] * d
    return e1 / np.linalg.norm(e1, axis=1, keepdims=True)


def _frames(mid, d, quality, contacts, angles, depths, tip_reach):
    """Grasp frames about each contact line: (P * A * D) tcp transforms and their pair data.

    Hand y is the contact line, hand z (approach) turns about it by ``angles`` starting from the
    object axis most perpendicular to the line (so boxes get axis-aligned approaches); the tcp
    sits ``depth - tip_reach`` past the contact line's midpoint along the approach.
    """
    e1 = line_basis(d)
    e2 = np.cross(d, e1)
    z = np.cos(angles)[None, :, None] * e1[:, None] + np.sin(angles)[None, :, None] * e2[:, None]
    y = np.broadcast_to(d[:, None], z.shape)
    x = np.cross(y, z)
    p, a, nd = len(d), len(angles), len(depths)
    tcp = np.zeros((p, a, nd, 4, 4))
    tcp[..., :3, 0] = x[:, :, None]
    tcp[..., :3, 1] = y[:, :, None]
    tcp[..., :3, 2] = z[:, :, None]
    shift = np.asarray(depths) - tip_reach
    tcp[..., :3, 3] = mid[:, None, None] + shift[None, None, :, None] * z[:, :, None]
    tcp[..., 3, 3] = 1.0
    rep = a * nd
    return (
        tcp.reshape(-1, 4, 4),
        np.repeat(quality, rep),
        np.repeat(contacts, rep, axis=0),
        np.tile(np.repeat(np.arange(nd), 1), p * a),
    )


def object_clear(obj, cfg, mid, d, n_angles: int, shifts, width) -> np.ndarray:
    """The ``"boxes"`` hand-vs-object check of :func:`surface_candidates`' grasps: (P, A, D)
    boolean, True where the hand at the grasp, opening and along the approach misses the object's
    collision pieces (see :mod:`~.grasp_clearance`)."""
    opening = np.clip(np.asarray(width) / 2.0 + cfg.clearance, 0.0, robot.FINGER_MAX)
    wide = np.clip(np.maximum(opening, cfg.approach_opening), 0.0, robot.FINGER_MAX)
    fams = clearance.hand_families(
        hand_boxes(), opening, wide, cfg.pregrasp_distance, cfg.approach_steps, cfg.object_margin
    )
    pieces = clearance.Pieces.of(obj.hulls)
    return clearance.clear_of_object(pieces, mid, d, line_basis(d), n_angles, shifts, fams)


def surface_candidates(obj, cfg, tip_reach: float):
    """Contact pairs on the true surface and their grasp frames (see the module docstring).

    Args:
        obj: the :class:`~mjx_reorient.world.objects.ObjectModel`.
        cfg: the :class:`~.grasp_config.GraspConfig`.
        tip_reach: how far the fingertips reach past the tcp along the approach [m].

    Returns:
        tcp (C, 4, 4), width (C,) [m], quality (C,), contacts (C, 2, 3) [m], in the object frame,
        sorted by quality (best first; ties in generation order).
    """
    mesh = obj.mesh
    pts, face = trimesh.sample.sample_surface(mesh, cfg.n_surface_samples, seed=cfg.seed)
    pts = np.asarray(pts, dtype=float)
    n1 = np.asarray(mesh.face_normals, dtype=float)[face]
    theta = cfg.cone_half_angle
    d = _cone_directions(-n1, theta, cfg.n_rays, np.random.default_rng([cfg.seed, 1]))
    pts = np.repeat(pts, cfg.n_rays, axis=0)
    n1 = np.repeat(n1, cfg.n_rays, axis=0)
    width, n2 = _surface_exits(mesh, pts, d)
    deadline.check()  # between the stages: a bounded caller's deadline (mjx_reorient.deadline)
    if cfg.balance_rays:
        # Second rays along the bisector of the first ray's two normals: across faces that are
        # not parallel (triangular sections, cones, wedges) this is the line of best friction
        # margin, which random directions in the cone rarely hit.
        hit = width > 0
        b = -n1[hit] + n2[hit]
        norm = np.linalg.norm(b, axis=1)
        ok = norm > 1e-9
        b = b[ok] / norm[ok, None]
        src, srcn = pts[hit][ok], n1[hit][ok]
        w2, m2 = _surface_exits(mesh, src, b)
        pts, n1 = np.concatenate([pts, src]), np.concatenate([n1, srcn])
        d, width, n2 = np.concatenate([d, b]), np.concatenate([width, w2]), np.concatenate([n2, m2])
        deadline.check()
    p2 = pts + width[:, None] * d
    quality, in_cone = _pair_quality(obj, cfg, pts, p2, d, n1, n2)
    keep = (width >= cfg.min_width) & (width <= cfg.max_width) & in_cone & (quality > cfg.alpha)
    pts, p2, d, width, quality = pts[keep], p2[keep], d[keep], width[keep], quality[keep]
    mid = 0.5 * (pts + p2)
    rows = contact_pairs_nms(mid, d, quality, cfg.pair_nms_distance, cfg.pair_nms_angle)
    pts, p2, d, width, quality, mid = (a[rows] for a in (pts, p2, d, width, quality, mid))
    angles = 2.0 * np.pi * np.arange(cfg.n_approach) / cfg.n_approach
    depths = np.asarray(cfg.finger_depths, dtype=float)
    contacts = np.stack([pts, p2], axis=1)
    tcp, q, c, depth_idx = _frames(mid, d, quality, contacts, angles, depths, tip_reach)
    # Deeper fingertips hold more surely; shallow ones are there for flat objects.
    shallow = (depths.max() - depths[depth_idx]) / max(depths.max(), 1e-9)
    q = q * (1.0 - cfg.shallow_penalty * shallow)
    w = np.repeat(width, len(angles) * len(depths))
    good = q > cfg.alpha  # the threshold holds for the final quality
    deadline.check()
    if cfg.object_check == "boxes" and good.any():
        good &= object_clear(obj, cfg, mid, d, len(angles), depths - tip_reach, width).reshape(-1)
    order = np.flatnonzero(good)[np.argsort(-q[good], kind="stable")]
    return tcp[order], w[order], q[order], c[order]


# ---------------------------------------------------------------------------------------------
# The generator before issue 9 (baseline): contacts on the convex pieces, one depth.


def _planes(obj) -> tuple[np.ndarray, np.ndarray]:
    """Face planes of every piece, padded: normals (P, F, 3), offsets (P, F); inside: n.x <= d."""
    hulls = obj.hulls
    f = max(len(h.faces) for h in hulls)
    normals = np.zeros((len(hulls), f, 3))
    offsets = np.ones((len(hulls), f))  # padding planes 0.x <= 1 hold everywhere
    for k, h in enumerate(hulls):
        n = np.asarray(h.face_normals)
        normals[k, : len(n)] = n
        offsets[k, : len(n)] = np.einsum("ij,ij->i", n, np.asarray(h.triangles_center))
    return normals, offsets


def _inside_any(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Whether points (N, 3) lie strictly inside at least one piece, (N,)."""
    s = np.einsum("pfk,nk->npf", normals, points) - offsets[None]
    return np.any(s.max(axis=2) < 0.0, axis=1)


def _ray_exit(origins, dirs, normals, offsets):
    """Where rays starting inside the union of convex pieces leave it: ``t`` (R,) and the exit
    face's outward normal (R, 3)."""
    r = origins.shape[0]
    denom = np.einsum("pfk,rk->rpf", normals, dirs)
    num = offsets[None] - np.einsum("pfk,rk->rpf", normals, origins)
    with np.errstate(divide="ignore", invalid="ignore"):
        tt = num / denom
    exit_t = np.where(denom > 1e-12, tt, np.inf)
    entry_t = np.where(denom < -1e-12, tt, -np.inf)
    parallel_out = (np.abs(denom) <= 1e-12) & (num < 0)
    t_out = exit_t.min(axis=2)
    t_in = entry_t.max(axis=2)
    face = exit_t.argmin(axis=2)
    valid = (t_in <= t_out) & ~parallel_out.any(axis=2) & (t_out > 0)
    reach = np.zeros(r)
    for _ in range(normals.shape[0]):
        cont = valid & (t_in <= reach[:, None] + _EPS) & (t_out > reach[:, None])
        new = np.where(cont, t_out, reach[:, None]).max(axis=1)
        if np.all(new == reach):
            break
        reach = new
    hit_piece = np.argmax(np.where(valid, np.abs(t_out - reach[:, None]) < 1e-12, False), axis=1)
    hit_face = face[np.arange(r), hit_piece]
    return reach, normals[hit_piece, hit_face]


def hull_candidates(obj, cfg, tip_reach: float):
    """The pre-issue-9 generator: contacts on the convex pieces, ``n_approach`` approaches about
    each contact line, the single depth ``finger_depths[0]``; same outputs as
    :func:`surface_candidates`."""
    normals, offsets = _planes(obj)
    surface = trimesh.util.concatenate(list(obj.hulls))
    pts, face = trimesh.sample.sample_surface(surface, cfg.n_surface_samples, seed=cfg.seed)
    pts = np.asarray(pts)
    n1 = np.asarray(surface.face_normals)[face]
    outside = ~_inside_any(pts + _EPS * n1, normals, offsets)
    pts, n1 = pts[outside], n1[outside]
    theta = cfg.cone_half_angle
    d = _cone_directions(-n1, theta, cfg.n_rays, np.random.default_rng([cfg.seed, 1]))
    pts = np.repeat(pts, cfg.n_rays, axis=0)
    n1 = np.repeat(n1, cfg.n_rays, axis=0)
    t, n2 = _ray_exit(pts, d, normals, offsets)
    p2 = pts + t[:, None] * d
    quality, in_cone = _pair_quality(obj, cfg, pts, p2, d, n1, n2)
    keep = (t >= cfg.min_width) & (t <= cfg.max_width) & in_cone & (quality > cfg.alpha)
    pts, p2, d, t, quality = pts[keep], p2[keep], d[keep], t[keep], quality[keep]
    mid = 0.5 * (pts + p2)
    angles = 2.0 * np.pi * np.arange(cfg.n_approach) / cfg.n_approach
    contacts = np.stack([pts, p2], axis=1)
    depths = np.asarray(cfg.finger_depths[:1], dtype=float)
    tcp, q, c, _ = _frames(mid, d, quality, contacts, angles, depths, tip_reach)
    w = np.repeat(t, len(angles))
    order = np.argsort(-q, kind="stable")
    return tcp[order], w[order], q[order], c[order]
