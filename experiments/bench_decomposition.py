"""Time the CoACD convex decomposition of user meshes: first run (cache miss) vs cached.

Usage: .venv/bin/python experiments/bench_decomposition.py [--repeats 3]

Concave test meshes are built here (no files needed): a cup, a mug with a handle, a bowl and a
square box with a cavity. For each: the median time over repeats of ``load_mesh_object`` with a
cold cache (a fresh cache directory per repeat), with a warm cache, and with one convex hull
(``decomposition=None``, the previous behaviour, as the baseline); pieces, the largest piece's
vertex count, and whether probe points in the cavity are free space.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh


def meshes() -> dict[str, tuple[trimesh.Trimesh, np.ndarray]]:
    """name -> (mesh in metres, (P, 3) points that must be free space)."""
    out = {}
    r0, r1, h, b = 0.04, 0.034, 0.09, 0.008
    cup = trimesh.creation.revolve(
        np.array([[0, 0], [r0, 0], [r0, h], [r1, h], [r1, b], [0, b]]), sections=32
    )
    cavity = np.array([[0, 0, 0.03], [0, 0, 0.06], [0.015, 0.01, 0.05]])
    out["cup"] = (cup, cavity)
    handle = trimesh.creation.torus(major_radius=0.025, minor_radius=0.006)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([r0 + 0.012, 0, 0.045])
    mug = trimesh.util.concatenate([cup, handle])
    out["mug"] = (mug, np.concatenate([cavity, [[r0 + 0.02, 0, 0.045]]]))  # + inside the handle
    a = np.linspace(0, np.pi / 2, 10)
    outer = np.stack([0.06 * np.sin(a), 0.06 - 0.06 * np.cos(a)], 1)
    inner = np.stack([0.054 * np.sin(a), 0.06 - 0.054 * np.cos(a)], 1)[::-1]
    bowl = trimesh.creation.revolve(np.concatenate([outer, inner]), sections=32)
    out["bowl"] = (bowl, np.array([[0, 0, 0.03], [0.02, 0, 0.045]]))
    s = 0.05 * np.sqrt(2)  # a square box (10 cm sides, 6 cm tall, 4 mm walls): revolve with 4 sides
    box = trimesh.creation.revolve(
        np.array([[0, 0], [s, 0], [s, 0.06], [s - 0.0057, 0.06], [s - 0.0057, 0.005], [0, 0.005]]),
        sections=4,
    )
    out["open_box"] = (box, np.array([[0, 0, 0.03], [0.01, 0.01, 0.05]]))
    return out


def free(obj, points) -> bool:
    return not any((hull.nearest.signed_distance(points) > 0).any() for hull in obj.hulls)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default="experiments/results/decomposition.json")
    args = parser.parse_args()
    from mjx_reorient.world.objects import load_mesh_object

    rows = []
    work = Path(tempfile.mkdtemp())
    for name, (mesh, probes) in meshes().items():
        path = work / f"{name}.stl"
        mesh.export(path)
        cold, warm, hull = [], [], []
        for rep in range(args.repeats):
            os.environ["MJX_REORIENT_CACHE"] = str(work / f"cache_{name}_{rep}")
            t0 = time.perf_counter()
            obj = load_mesh_object(path)
            cold.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            again = load_mesh_object(path)
            warm.append(time.perf_counter() - t0)
            assert len(again.hulls) == len(obj.hulls)
            t0 = time.perf_counter()
            one = load_mesh_object(path, decomposition=None)
            hull.append(time.perf_counter() - t0)
        row = {
            "mesh": name,
            "faces": len(mesh.faces),
            "pieces": len(obj.hulls),
            "max_piece_vertices": max(len(h.vertices) for h in obj.hulls),
            "cavity_free": free(obj, probes),
            "cavity_free_single_hull": free(one, probes),
            "first_run_s": statistics.median(cold),
            "cached_s": statistics.median(warm),
            "single_hull_s": statistics.median(hull),
            "first_run_all_s": cold,
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
