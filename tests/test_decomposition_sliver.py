"""A convex piece whose hull has a sliver facet (nearly collinear corners on a subdivided
cylinder's cap rim): trimesh's hull drops the facet and leaves a hole; the piece is kept from
qhull's own facets (novel_dev2 n041_tall failed to load with "convex decomposition left no piece
with volume")."""

from __future__ import annotations

from pathlib import Path

import trimesh

MESH = Path(__file__).resolve().parents[1] / "experiments/problems/novel_dev2/meshes/tall_041.ply"


def test_sliver_facet_piece_is_kept(monkeypatch, tmp_path):
    from mjx_reorient.world.decomposition import decompose

    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path))
    mesh = trimesh.load(MESH)
    pieces, _ = decompose(mesh)
    assert len(pieces) >= 1
    assert all(p.is_watertight and p.is_convex for p in pieces)
    total = sum(p.volume for p in pieces)
    assert 0.9 * mesh.volume < total <= mesh.convex_hull.volume * (1 + 1e-6)
