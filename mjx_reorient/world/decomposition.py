"""Convex collision pieces of user meshes: a fast point split (default) or CoACD, cached on disk.

A single convex hull fills a mug's cavity, a bowl's inside and the hole of a handle; MuJoCo and MJX
only collide convex meshes, so a concave object becomes a few convex pieces. The default method,
``split`` (:mod:`mjx_reorient.world.convex_split`), clusters surface and interior sample points of a
closed mesh so that no cluster's hull holds the cavity (1-2 CPU seconds); CoACD (Wei et al.,
SIGGRAPH 2022, the ``coacd`` package; ``method="coacd"``, and the fallback for meshes that are not
closed) cuts the mesh along its concave regions (a minute and more on this CPU). Each piece is then
clipped to the true surface's convex hull (so no piece reaches below the true lowest point in any
orientation: resting on the true surface is resting for the collision geometry too) and reduced to
at most ``max_vertices`` vertices by keeping a subset of its own vertices (the piece shrinks, never
grows).

Results are cached by a hash of the scaled mesh and the settings, in
:func:`mjx_reorient.diskcache.cache_dir` (``$MJX_REORIENT_CACHE``, else
``$XDG_CACHE_HOME/mjx_reorient``, else ``~/.cache/mjx_reorient``), under ``coacd/<sha256>.npz``. A
cache that cannot be written is skipped.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from mjx_reorient.diskcache import cache_dir, read_npz, write_npz
from mjx_reorient.errors import InvalidConfig, InvalidMesh

__all__ = [
    "DEFAULT",
    "DecompositionConfig",
    "cache_dir",
    "concavity",
    "decompose",
    "farthest_points",
    "inscribed_hull",
]

_CACHE_FORMAT = "mjx_reorient.coacd/3"
"""Bumped whenever the post-processing changes, so stale cache entries are not reused."""


MERGE_DISTANCE = 1e-5
"""Piece vertices closer than about this [m] are merged into one."""


@dataclass(frozen=True)
class DecompositionConfig:
    """Settings of the convex decomposition of a user mesh (CoACD's own names for its fields)."""

    method: str = "split"
    """``"split"``: split the mesh's sample points until no piece's hull fills a cavity
    (:mod:`mjx_reorient.world.convex_split`, a fraction of a second; closed meshes only, others
    fall back to CoACD); ``"coacd"``: CoACD (a minute and more a concave mesh on this CPU)."""
    grid_points: int = 10000
    """``"split"``: grid points over the bounding box that sort inside / cavity (spacing about
    1.5 mm for a 5 cm cube, 3 mm for a 10 cm one)."""
    surface_points: int = 4000
    """``"split"``: surface samples that pieces are spanned by (besides the vertices)."""
    threshold: float = 0.05
    """CoACD concavity threshold, relative to the mesh size in (0.01, 1]: lower keeps finer
    concave detail and gives more pieces."""
    max_pieces: int = 16
    """Most convex pieces (CoACD ``max_convex_hull``, merging the closest ones beyond it)."""
    max_vertices: int = 64
    """Most vertices of one piece (MJX's ``maxhullvert`` limit)."""
    resolution: int = 1000
    """CoACD sampling resolution of the concavity metric (its default is 2000; slower)."""
    preprocess_resolution: int = 50
    """Voxel resolution of CoACD's manifold remeshing, used only for non-manifold input."""
    mcts_iterations: int = 60
    """CoACD tree-search iterations per cut (its default is 150)."""
    mcts_nodes: int = 15
    """CoACD tree-search child nodes per cut (its default is 20)."""
    mcts_max_depth: int = 3
    """CoACD tree-search depth."""
    seed: int = 0
    """CoACD random seed: the same mesh and settings give the same pieces."""
    min_volume: float = 1e-9
    """Pieces with less volume in [m^3] (1 mm^3) are dropped: slivers carry no shape."""
    convex_tolerance: float = 0.002
    """A mesh whose convex hull stays within this distance in [m] of its surface is taken as
    convex: one piece, no CoACD run (boxes, balls, cans, dense scans of convex things)."""
    max_faces: int = 2000
    """Denser meshes are simplified (quadric decimation) to this many faces before CoACD, whose
    run time grows with the face count (about 9 s at 256 faces and 50 s at 16k on this CPU);
    the pieces are still clipped to the hull of the full surface."""

    def __post_init__(self):
        if not (0.0 < self.threshold <= 1.0):
            raise InvalidConfig(f"threshold: must be in (0, 1], got {self.threshold}")
        if self.max_pieces < 1:
            raise InvalidConfig(f"max_pieces: must be >= 1, got {self.max_pieces}")
        if self.max_vertices < 4:
            raise InvalidConfig(f"max_vertices: must be >= 4, got {self.max_vertices}")
        if not (self.convex_tolerance >= 0.0):
            raise InvalidConfig(f"convex_tolerance: must be >= 0 m, got {self.convex_tolerance}")
        if self.method not in ("split", "coacd"):
            raise InvalidConfig(f"method: 'split' or 'coacd', got {self.method!r}")
        names = ("resolution", "preprocess_resolution", "mcts_iterations", "mcts_nodes")
        names += ("grid_points", "surface_points")
        for name in names + ("max_faces",):
            if getattr(self, name) < 1:
                raise InvalidConfig(f"{name}: must be >= 1, got {getattr(self, name)}")


def farthest_points(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of ``k`` points by farthest-point sampling from the point farthest from the mean
    (deterministic: the same points give the same indices)."""
    first = int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    chosen = [first]
    dist = np.linalg.norm(points - points[first], axis=1)
    for _ in range(k - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(points - points[nxt], axis=1))
    return np.asarray(chosen)


def _merge_close(points: np.ndarray, distance: float) -> np.ndarray:
    """``points`` without those within ``distance`` [m] of an earlier kept one."""
    from scipy.spatial import cKDTree

    drop = np.zeros(len(points), dtype=bool)
    for i, j in sorted(cKDTree(points).query_pairs(distance)):
        if not drop[i]:
            drop[j] = True
    return points[~drop]


def _piece_mesh(points: np.ndarray) -> trimesh.Trimesh | None:
    """Watertight convex mesh of ``points``' hull; near-duplicate corners (clipping leaves them,
    and they make qhull's facets inconsistent) are merged at growing distances until it is."""
    for distance in (MERGE_DISTANCE, 1e-4, 1e-3):
        try:
            hull = trimesh.convex.convex_hull(_merge_close(points, distance))
        except Exception:  # noqa: BLE001 - qhull on degenerate input
            return None
        mesh = trimesh.Trimesh(vertices=hull.vertices, faces=hull.faces, process=True)
        if mesh.is_watertight and mesh.is_convex and mesh.volume > 0:
            return mesh
    # qhull's facets as they are: trimesh drops a sliver facet of nearly collinear corners (a
    # subdivided cylinder's cap rim, novel_dev2 tall_041), which leaves a hole
    try:
        sc = ConvexHull(points)
    except (QhullError, ValueError):
        return None
    used = np.unique(sc.simplices)
    remap = np.full(len(points), -1)
    remap[used] = np.arange(len(used))
    mesh = trimesh.Trimesh(vertices=points[used], faces=remap[sc.simplices], process=False)
    mesh.fix_normals()
    if mesh.is_watertight and mesh.is_convex and mesh.volume > 0:
        return mesh
    return None


def inscribed_hull(points: np.ndarray, max_vertices: int) -> np.ndarray | None:
    """Vertices (V <= max_vertices, 3) of a convex hull spanned by a subset of ``points``.

    The hull of a farthest-point subset of ``points`` (pass hull vertices for the best fit): it
    lies inside the hull of ``points``. None if the points span no volume.
    """
    verts = np.asarray(points, dtype=float)
    if len(verts) > 64 * max_vertices:  # a dense scan: farthest points of an even subset
        verts = verts[:: len(verts) // (64 * max_vertices)]
    verts = _merge_close(verts, MERGE_DISTANCE)
    k = min(max_vertices, len(verts))
    while k >= 4:
        try:
            sub = ConvexHull(verts[farthest_points(verts, k)])
        except QhullError:
            return None
        if len(sub.vertices) <= max_vertices:
            return sub.points[sub.vertices]
        k -= 1
    return None


def _clip(points: np.ndarray, bound: np.ndarray) -> np.ndarray | None:
    """Vertices of hull(points) intersected with ``{x: bound[:, :3] @ x + bound[:, 3] <= 0}``."""
    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError):
        return None
    if np.max(points @ bound[:, :3].T + bound[:, 3]) <= 1e-9:
        return points[hull.vertices]
    inner = points[hull.vertices].mean(axis=0)
    if np.max(bound[:, :3] @ inner + bound[:, 3]) >= -1e-7:
        return None  # the piece's centre is outside the true hull: nothing sensible to keep
    try:
        hs = HalfspaceIntersection(np.concatenate([hull.equations, bound]), inner)
    except (QhullError, ValueError):
        return None
    return hs.intersections


def concavity(
    mesh: trimesh.Trimesh, hull: ConvexHull | None = None, samples: int = 20000, seed: int = 0
) -> float:
    """Largest distance in [m] from the convex hull's surface to the mesh's surface (0 if convex).

    Estimated from ``samples`` surface points of each (plus the vertices) with a k-d tree; the
    estimate errs high by about the sample spacing. ``hull``: scipy's hull of the vertices.
    """
    from scipy.spatial import cKDTree

    if hull is None:
        hull = ConvexHull(np.asarray(mesh.vertices, dtype=float))
    hull = trimesh.Trimesh(hull.points, hull.simplices, process=False)  # for sampling only
    on_mesh, _ = trimesh.sample.sample_surface(mesh, samples, seed=seed)
    on_hull, _ = trimesh.sample.sample_surface(hull, max(samples // 10, 100), seed=seed + 1)
    tree = cKDTree(np.concatenate([np.asarray(mesh.vertices), on_mesh]))
    d, _ = tree.query(np.concatenate([np.asarray(hull.vertices), on_hull]))
    return float(d.max())


def _simplified(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
    """``mesh`` decimated to about ``max_faces`` faces, closed holes filled where possible."""
    out = mesh.copy()
    if len(out.faces) > max_faces:
        try:
            out = out.simplify_quadric_decimation(face_count=max_faces)
        except Exception:  # noqa: BLE001 - fast-simplification missing or failing: keep the mesh
            pass
    if not out.is_watertight:
        out.fill_holes()  # CoACD remeshes non-manifold input on a voxel grid: slow and coarse
    return out


def _key(
    vertices: np.ndarray, faces: np.ndarray, bound: np.ndarray, cfg: DecompositionConfig
) -> str:
    from importlib.metadata import version

    h = hashlib.sha256()
    h.update(json.dumps([_CACHE_FORMAT, version("coacd"), asdict(cfg)], sort_keys=True).encode())
    h.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    h.update(np.ascontiguousarray(bound, dtype=np.float64).tobytes())
    return h.hexdigest()


def _read_cache(path: Path) -> list[np.ndarray] | None:
    z = read_npz(path, ("vertices", "counts"))
    if z is None:
        return None
    verts, counts = z["vertices"], z["counts"]
    if counts.sum() != len(verts) or len(counts) == 0:
        return None
    return np.split(verts, np.cumsum(counts)[:-1])


def _write_cache(path: Path, pieces: list[np.ndarray]) -> None:
    write_npz(path, vertices=np.concatenate(pieces), counts=np.array([len(p) for p in pieces]))


def _run_coacd(mesh: trimesh.Trimesh, cfg: DecompositionConfig) -> list[np.ndarray]:
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32)),
        threshold=cfg.threshold,
        max_convex_hull=cfg.max_pieces,
        preprocess_mode="auto",
        preprocess_resolution=cfg.preprocess_resolution,
        resolution=cfg.resolution,
        mcts_nodes=cfg.mcts_nodes,
        mcts_iterations=cfg.mcts_iterations,
        mcts_max_depth=cfg.mcts_max_depth,
        merge=True,
        decimate=True,
        max_ch_vertex=cfg.max_vertices,
        seed=cfg.seed,
    )
    return [np.asarray(v, dtype=float) for v, _ in parts]


def _run_split(mesh: trimesh.Trimesh, cfg: DecompositionConfig) -> list[np.ndarray]:
    from mjx_reorient.world.convex_split import split_points

    return split_points(
        mesh, cfg.max_pieces, cfg.convex_tolerance, cfg.grid_points, cfg.surface_points, cfg.seed
    ).pieces


def _run(mesh: trimesh.Trimesh, cfg: DecompositionConfig) -> list[np.ndarray]:
    """Raw pieces (vertex arrays) by the configured method; CoACD for meshes with holes."""
    if cfg.method == "split":
        closed = mesh if mesh.is_watertight else _simplified(mesh, len(mesh.faces))
        if closed.is_watertight and closed.is_volume:
            return _run_split(closed, cfg)
    return _run_coacd(_simplified(mesh, cfg.max_faces), cfg)


DEFAULT = DecompositionConfig()
"""The settings user meshes get unless told otherwise."""


def decompose(
    mesh: trimesh.Trimesh,
    config: DecompositionConfig = DEFAULT,
    hull: ConvexHull | None = None,
    use_cache: bool = True,
) -> tuple[list[trimesh.Trimesh], bool]:
    """Convex pieces of ``mesh`` (in its frame, [m]) and whether they came from the cache.

    Each piece is convex, has at least ``config.min_volume``, at most ``config.max_vertices``
    vertices, and lies inside the convex hull of the mesh's vertices (``hull``: scipy's hull of
    them, computed if not given). At most ``config.max_pieces`` pieces.

    Raises:
        InvalidMesh: if no piece with volume remains (a degenerate mesh).
    """
    verts = np.asarray(mesh.vertices, dtype=float)
    bound_hull = ConvexHull(verts) if hull is None else hull
    hull_pts = bound_hull.points[bound_hull.vertices]
    key = _key(verts, np.asarray(mesh.faces), hull_pts, config)
    path = cache_dir() / "coacd" / f"{key}.npz"
    pieces = _read_cache(path) if use_cache else None
    cached = pieces is not None
    if pieces is None and concavity(mesh, bound_hull) <= config.convex_tolerance:
        one = inscribed_hull(hull_pts, config.max_vertices)
        if one is None:
            raise InvalidMesh("mesh has zero volume (flat or degenerate)")
        pieces = [one]  # cheap: not cached
    elif pieces is None:
        bound = bound_hull.equations  # rows [n, c], n unit, n.x + c <= 0 inside
        pieces = []
        for raw in _run(mesh, config):
            clipped = _clip(raw, bound)
            small = None if clipped is None else inscribed_hull(clipped, config.max_vertices)
            if small is not None and ConvexHull(small).volume >= config.min_volume:
                pieces.append(small)
        if not pieces:
            raise InvalidMesh("convex decomposition left no piece with volume")
        if use_cache:
            _write_cache(path, pieces)
    out = [m for m in (_piece_mesh(p) for p in pieces) if m is not None]
    if not out:
        raise InvalidMesh("convex decomposition left no piece with volume")
    return out, cached
