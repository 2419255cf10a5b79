"""Table II's protocol on meshes outside the library: new shapes written to files, problems by path.

    .venv/bin/python experiments/user_meshes.py --n 20 \\
        --out experiments/results/2026-12-15/user_meshes
    .venv/bin/python experiments/table2_single.py --problems-dir \\
        experiments/results/2026-12-15/user_meshes/problems --section user_meshes ...

Step 1 (this script): ``--n-meshes`` shapes that are not in ``world.objects``' library, drawn with
seeded random parameters by trimesh (no boolean engine is installed, so "unions" are two closed
parts in one file, as a user's CAD export often is):

* ``twisted``: a subdivided box twisted about its long axis and tapered;
* ``lumpy``: an icosphere scaled to an ellipsoid and displaced by low-frequency noise;
* ``hammer``: a handle cylinder and a head box (union of two parts);
* ``bulge``: a cylinder whose radius swells with a random profile;
* ``bent``: a capsule bent into an arc (a banana).

They go to ``experiments/meshes/<name>.obj`` (odd ones as ``.stl``), a few kB each. Step 2: ``--n``
problems, each one mesh (cycled) loaded from its file (``{"mesh": path}`` in the problem file, as a
user would write it), at two different stable placements in the clutter (>= 5 items) of
``world.problem.sample_problem(seed)``'s scene, kept only when the start and the goal have a usable
grasp (``motion.problems.graspable``). Files go to ``<out>/problems/``; solving them is
``table2_single.py --problems-dir`` (the same solvers, budgets, checking and cache).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
MESH_DIR = HERE / "meshes"
KINDS = ("twisted", "lumpy", "hammer", "bulge", "bent")


def _twisted(rng):
    import trimesh

    sx, sy, sz = rng.uniform(0.035, 0.055), rng.uniform(0.03, 0.05), rng.uniform(0.08, 0.14)
    m = trimesh.creation.box((sx, sy, sz)).subdivide().subdivide()
    v = m.vertices.copy()
    t = (v[:, 2] / sz + 0.5) * rng.uniform(0.5, 1.2)  # twist [rad] grows along z
    taper = 1.0 - rng.uniform(0.0, 0.35) * (v[:, 2] / sz + 0.5)
    c, s = np.cos(t), np.sin(t)
    x, y = v[:, 0] * taper, v[:, 1] * taper
    m.vertices = np.stack([c * x - s * y, s * x + c * y, v[:, 2]], 1)
    return m


def _lumpy(rng):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=2)
    v = m.vertices * rng.uniform([0.022, 0.02, 0.03], [0.032, 0.03, 0.06])
    k = rng.normal(size=(3, 3)) * 2.0
    noise = sum(np.sin(v @ (k[i] * 40.0) + rng.uniform(0, 6.3)) for i in range(3)) / 3.0
    m.vertices = v * (1.0 + 0.18 * noise[:, None])
    return m


def _hammer(rng):
    import trimesh

    r, h = rng.uniform(0.012, 0.018), rng.uniform(0.10, 0.15)
    handle = trimesh.creation.cylinder(radius=r, height=h, sections=16)
    head = trimesh.creation.box(
        (rng.uniform(0.07, 0.10), rng.uniform(0.025, 0.035), rng.uniform(0.025, 0.035))
    )
    head.apply_translation((0.0, 0.0, h / 2))
    return trimesh.util.concatenate([handle, head])


def _bulge(rng):
    import trimesh

    m = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=20)
    m = m.subdivide()
    h, r = rng.uniform(0.06, 0.12), rng.uniform(0.018, 0.028)
    v = m.vertices.copy()
    a, ph = rng.uniform(0.15, 0.45), rng.uniform(0, np.pi)
    prof = r * (1.0 + a * np.sin(np.pi * (v[:, 2] + 0.5) + ph))
    m.vertices = np.stack([v[:, 0] * prof, v[:, 1] * prof, v[:, 2] * h], 1)
    return m


def _bent(rng):
    import trimesh

    r, length = rng.uniform(0.013, 0.02), rng.uniform(0.10, 0.15)
    m = trimesh.creation.capsule(height=length, radius=r, count=[12, 12])
    v = m.vertices.copy()
    rad = length / rng.uniform(0.8, 1.6)  # bend radius [m]
    th = v[:, 2] / rad
    m.vertices = np.stack(
        [(rad + v[:, 0]) * np.cos(th) - rad, v[:, 1], (rad + v[:, 0]) * np.sin(th)], 1
    )
    return m


GEN = {"twisted": _twisted, "lumpy": _lumpy, "hammer": _hammer, "bulge": _bulge, "bent": _bent}


def write_meshes(n: int, seed: int, folder: Path = MESH_DIR) -> list[Path]:
    """``n`` meshes (kinds cycled, parameters from ``seed``) as OBJ / STL files; returns paths."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        kind = KINDS[i % len(KINDS)]
        path = folder / f"{kind}_{i:02d}.{'stl' if i % 3 == 2 else 'obj'}"
        if not path.exists():
            m = GEN[kind](np.random.default_rng([seed, i]))
            m.vertices -= m.bounds.mean(0)  # the file's frame at the box centre
            m.export(path)
        paths.append(path)
    return paths


def _pose(stable, k, yaw, xy):
    from scipy.spatial.transform import Rotation

    r = Rotation.from_euler("z", yaw).as_matrix() @ stable.rotations[k]
    q = Rotation.from_matrix(r).as_quat(scalar_first=True)
    return [float(xy[0]), float(xy[1]), float(stable.heights[k]), *map(float, q)]


def write_problems(meshes: list[Path], n: int, seed: int, out: Path, clutter: int) -> list[Path]:
    """``n`` graspable problems of the meshes (cycled) in sampled clutter; returns their files."""
    from mjx_reorient.errors import ReorientError
    from mjx_reorient.motion.problems import graspable
    from mjx_reorient.world import placements
    from mjx_reorient.world.objects import load_mesh_object
    from mjx_reorient.world.problem import (
        SampleConfig,
        problem_from_dict,
        sample_problem,
        save_problem,
    )

    out.mkdir(parents=True, exist_ok=True)
    files = []
    for i in range(n):
        mesh = meshes[i % len(meshes)]
        pf = out / f"u{i:02d}_{mesh.stem}.json"
        if pf.exists():
            files.append(pf)
            continue
        obj = load_mesh_object(mesh)
        st = placements.stable_placements(obj)
        rng = np.random.default_rng([seed, i])
        done = False
        for j in range(40):
            base = sample_problem([seed, i, j], SampleConfig(n_clutter=clutter)).to_dict()
            ks = rng.choice(
                len(st.probs), size=2, replace=len(st.probs) < 2, p=st.probs / st.probs.sum()
            )
            xy = []
            for _ in range(2):
                r, a = rng.uniform(0.40, 0.65), rng.uniform(-0.9, 0.9)
                xy.append((r * np.cos(a), r * np.sin(a)))
            if np.hypot(*np.subtract(xy[0], xy[1])) < 0.15:
                continue
            data = dict(base)
            data["object"] = {"mesh": os.path.relpath(mesh.resolve(), out.resolve())}
            data["start_pose"] = _pose(st, int(ks[0]), rng.uniform(-np.pi, np.pi), xy[0])
            data["goal_pose"] = _pose(st, int(ks[1]), rng.uniform(-np.pi, np.pi), xy[1])
            try:
                problem = problem_from_dict(data, base_dir=out)
            except ReorientError:
                continue  # overlaps clutter or off the table: draw again
            if not graspable(problem):
                continue
            save_problem(problem, pf)  # snapped poses; the mesh path relative to pf
            (pf.with_suffix(".screen.json")).write_text(
                json.dumps({"needs_reorientation": None, "screen": f"placements {ks.tolist()}"})
            )
            print(f"{pf.name}: placements {ks.tolist()} (draw {j})", flush=True)
            files.append(pf)
            done = True
            break
        if not done:
            print(f"{mesh.name}: no graspable problem in 40 draws", flush=True)
    return files


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=20, help="problems")
    ap.add_argument("--n-meshes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--clutter", type=int, default=5)
    ap.add_argument("--meshes-dir", default=str(MESH_DIR))
    ap.add_argument("--out", default="experiments/results/2026-12-15/user_meshes")
    args = ap.parse_args(argv)
    meshes = write_meshes(args.n_meshes, args.seed, Path(args.meshes_dir))
    files = write_problems(meshes, args.n, args.seed, Path(args.out) / "problems", args.clutter)
    print(
        f"{len(meshes)} meshes in {args.meshes_dir}, {len(files)} problems in {args.out}/problems"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
