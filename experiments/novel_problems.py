"""Problem sets of meshes outside the object library: the benchmark of issues 15, 16 and 17.

    .venv/bin/python experiments/novel_problems.py --split dev --n 50 \\
        --out experiments/problems/novel_dev
    .venv/bin/python experiments/novel_problems.py --split test --n 50 \\
        --out experiments/problems/novel_test      # final measurements only

Problem ``i`` of a split has the seed ``base + i`` (``dev``: 10,000 on, ``dev2``: 50,000 on, a
second development set, ``test``: 90,000 on; a split holds at most 40,000 problems, so the three
are disjoint, and apart from every seed the library, ``user_meshes.py`` and ``sample-problem`` use
in the project's experiments). Its mesh is new: family ``FAMILIES[i %
len(FAMILIES)]`` of ``mesh_families.py`` with parameters from ``[MESH_SALT, seed]``, every sixth
non-concave one subdivided to 1k-10k faces. It is written to ``<out>/meshes/`` (OBJ, STL or PLY)
and named by path in the problem file, as a user would. The scene is the clutter (>= 5 items) and
table of ``world.problem.sample_problem([seed, draw])``; the start and the goal are stable resting
poses (mostly the project's placements, some of trimesh's other stable poses, e.g. a lying bottle
rolled onto another facet), at random yaw and spots 0.40-0.65 m from the base; the goal rests on
another face than the start in 85% of problems. A draw is kept only when the hand has at least one
grasp free of the table, the clutter and the object at the start and at the goal
(``PoseFilter.free``, grasps at most 7 cm wide as the sequence uses; IK is not required, nor is
solvability: the hard ones are the point). Non-concave meshes are screened with one convex hull as
the object's collision shape (no CoACD: it contains the true pieces, so a grasp free of it is free
of them, and validation against it implies validation against them); concave ones with their CoACD
pieces. Grasps are computed in a temporary cache (``MJX_REORIENT_CACHE``).

Writes ``<out>/problems/*.json``, ``<out>/meshes/*`` and ``<out>/index.json`` (per problem: file,
family, mesh, faces, seed, draw, start/goal placement ids in ``stable_placements(obj)`` (null: a
stable pose the project's list merged away or dropped), free grasps at each end, whether the
orientation changes). Same arguments, same files.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import warnings
from collections import Counter
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from mesh_families import CONCAVE, make_mesh  # noqa: E402

SPLITS = {"dev": 10_000, "dev2": 50_000, "test": 90_000}
"""First problem seed of each split; a split holds at most ``MAX_N`` problems."""
MAX_N = 40_000
MESH_SALT = 0x4E4F56  # "NOV": mesh parameters come from [MESH_SALT, seed], never used elsewhere
FAMILIES = (
    "plate", "bottle", "tall", "bowl", "slab", "twisted", "bar",
    "bottle", "cup", "lumpy", "hammer", "bulge", "bent", "tall",
)  # fmt: skip
"""The cycle of families: flat x3, bottle x2, tall x2, concave x2 and user_meshes.py's five."""
DRAWS = 60
"""Draws of scene and poses tried per problem before the problem is skipped."""
MAX_WIDTH = 0.07
"""Widest grasp counted [m]: the sequence's ``max_grasp_width`` (free moves open the fingers)."""
REORIENT_SHARE = 0.85
"""Share of problems whose goal rests on another face than the start."""
RAW_SHARE = 0.3
"""Share of ends drawn from trimesh's stable poses instead of the project's placements."""


def problem_seed(split: str, i: int) -> int:
    """The seed of problem ``i`` of ``split``."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {sorted(SPLITS)}, got {split!r}")
    if not 0 <= i < MAX_N:
        raise ValueError(f"problem index must be in [0, {MAX_N}), got {i}")
    return SPLITS[split] + i


def write_mesh(i: int, seed: int, folder: Path, families=FAMILIES) -> tuple[Path, str, int]:
    """Mesh of problem ``i`` (family cycled, parameters from ``seed``): path, family, faces."""
    family = families[i % len(families)]
    rng = np.random.default_rng([MESH_SALT, seed])
    dense = i % 6 == 5 and family not in CONCAVE
    hi = int(np.exp(rng.uniform(np.log(4000), np.log(10000)))) if dense else None
    mesh = make_mesh(family, rng, max_faces=hi)
    ext = "ply" if dense else ("obj", "stl", "ply")[i % 3]
    path = folder / f"{family}_{i:03d}.{ext}"
    folder.mkdir(parents=True, exist_ok=True)
    if ext == "obj":
        mesh.export(path, include_normals=False, digits=6)
    else:
        mesh.export(path)
    return path, family, len(mesh.faces)


def _rest_rotations(obj):
    """Orientations an end may take: the project's placements (ids) and trimesh's stable poses."""
    import trimesh

    from mjx_reorient.world import placements

    st = placements.stable_placements(obj)
    hull = trimesh.convex.convex_hull(obj.support)
    tfs, _ = trimesh.poses.compute_stable_poses(hull, center_mass=obj.com)
    raw = []
    for t in np.asarray(tfs):
        r = t[:3, :3]
        pose = np.concatenate([[0, 0, placements.resting_height(obj, r)], _quat(r)])
        if placements.is_statically_stable(obj, pose, margin=0.002):
            raw.append(r)
    return st, raw


def _quat(r):
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(r).as_quat(scalar_first=True)


def _placement_id(st, r) -> int | None:
    """Index of the project's placement that rests on the face of ``r``, else None."""
    from mjx_reorient.world.placements import MERGE_ANGLE_DEG

    down = -r[2]
    cos = st.normals @ down
    k = int(np.argmax(cos))
    return k if cos[k] > np.cos(np.deg2rad(MERGE_ANGLE_DEG)) else None


def _draw_rotation(rng, st, raw):
    if raw and rng.uniform() < RAW_SHARE:
        return raw[int(rng.integers(len(raw)))]
    w = np.sqrt(st.probs)
    return st.rotations[int(rng.choice(len(w), p=w / w.sum()))]


def _spot(rng) -> tuple[float, float]:
    """A table spot 0.40-0.65 m from the base, within 0.9 rad of straight ahead."""
    r, a = rng.uniform(0.40, 0.65), rng.uniform(-0.9, 0.9)
    return (r * np.cos(a), r * np.sin(a))


def _same_face(r1, r2) -> bool:
    from mjx_reorient.world.placements import MERGE_ANGLE_DEG

    return float(r1[2] @ r2[2]) > np.cos(np.deg2rad(MERGE_ANGLE_DEG))


def _pose(obj, r, yaw, xy) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    from mjx_reorient.world.placements import resting_height

    rz = Rotation.from_euler("z", yaw).as_matrix() @ r
    return np.array([xy[0], xy[1], resting_height(obj, rz), *_quat(rz)])


def free_grasps(pf, pose) -> int:
    """Grasps at ``pose`` whose hand is clear of table, clutter and object, <= 7 cm wide."""
    mask, _ = pf.free(pose)
    return int(np.count_nonzero(mask & (np.asarray(pf.grasps.width) <= MAX_WIDTH)))


def make_problem(i: int, seed: int, mesh: Path, family: str, out: Path, clutter=(5, 8)):
    """Problem ``i`` (see the module docstring) written to ``out/problems``; its index row (None
    when no draw qualified) and the count of rejected draws by reason."""
    import dataclasses

    from mjx_reorient.errors import ReorientError
    from mjx_reorient.motion.grasp_filter import PoseFilter
    from mjx_reorient.motion.problems import GraspableConfig
    from mjx_reorient.world.objects import load_mesh_object
    from mjx_reorient.world.problem import (
        SampleConfig,
        sample_problem,
        save_problem,
        validate_problem,
    )

    pdir = out / "problems"
    pdir.mkdir(parents=True, exist_ok=True)
    exact = family in CONCAVE
    obj = load_mesh_object(mesh) if exact else load_mesh_object(mesh, decomposition=None)
    st, raw = _rest_rotations(obj)
    cfg = GraspableConfig().grasp
    rng = np.random.default_rng([seed, 2])
    reorient = rng.uniform() < REORIENT_SHARE
    why = Counter()
    for draw in range(DRAWS):
        nc = int(rng.integers(clutter[0], clutter[1] + 1))
        r0 = _draw_rotation(rng, st, raw)
        r1 = r0
        for _ in range(20 if reorient else 0):  # the goal rests on another face
            r1 = _draw_rotation(rng, st, raw)
            if not _same_face(r0, r1):
                break
        while True:  # start and goal at least 15 cm apart
            xy = [_spot(rng), _spot(rng)]
            if np.hypot(*np.subtract(xy[0], xy[1])) >= 0.15:
                break
        yaws = rng.uniform(-np.pi, np.pi, 2)
        try:
            base = sample_problem([seed, draw], SampleConfig(n_clutter=nc))
        except ReorientError:
            why["scene"] += 1
            continue  # the sampler could not place the clutter: draw again
        if len(base.clutter) < clutter[0]:
            why["clutter"] += 1
            continue
        problem = dataclasses.replace(
            base,
            obj=obj,
            start_pose=_pose(obj, r0, yaws[0], xy[0]),
            goal_pose=_pose(obj, r1, yaws[1], xy[1]),
            object_source={"mesh": os.path.relpath(mesh.resolve(), pdir.resolve())},
            base_dir=pdir,
            notes=(),
        )
        try:
            problem = validate_problem(problem)
        except ReorientError:
            why["invalid"] += 1
            continue  # overlaps clutter or off the table: draw again
        pf = PoseFilter(problem, config=cfg)
        n0 = free_grasps(pf, problem.start_pose)
        n1 = free_grasps(pf, problem.goal_pose) if n0 else 0
        if n0 == 0 or n1 == 0:
            why["no free grasp at " + ("start" if n0 == 0 else "goal")] += 1
            continue
        name = f"n{i:03d}_{family}.json"
        save_problem(problem, pdir / name)
        return {
            "file": f"problems/{name}",
            "family": family,
            "mesh": os.path.relpath(mesh.resolve(), out.resolve()),
            "seed": seed,
            "draw": draw,
            "clutter": len(problem.clutter),
            "start_placement": _placement_id(st, r0),
            "goal_placement": _placement_id(st, r1),
            "placements": len(st.probs),
            "reorient": not _same_face(r0, r1),
            "free_grasps_start": n0,
            "free_grasps_goal": n1,
            "screened_with": "coacd" if exact else "hull",
        }, why
    return None, why


def generate(split: str, n: int, out: Path, families=FAMILIES, start: int = 0) -> list[dict]:
    """Problems ``start .. start+n-1`` of ``split`` into ``out``; returns the index rows."""
    out = Path(out)
    rows = []
    t_all = time.perf_counter()
    for i in range(start, start + n):
        seed = problem_seed(split, i)
        t = time.perf_counter()
        mesh, family, faces = write_mesh(i, seed, out / "meshes", families)
        row, why = make_problem(i, seed, mesh, family, out)
        dt = time.perf_counter() - t
        if row is None:
            mesh.unlink()
            print(
                f"{i:3d} {family:8s} {faces:5d} faces: no draw of {DRAWS} qualified {dict(why)} "
                f"({dt:.1f} s)",
                flush=True,
            )
            continue
        row["faces"] = faces
        rows.append(row)
        print(
            f"{i:3d} {family:8s} {faces:5d} faces  placements {row['start_placement']}->"
            f"{row['goal_placement']}  free grasps {row['free_grasps_start']}/"
            f"{row['free_grasps_goal']}  draw {row['draw']}  ({dt:.1f} s)",
            flush=True,
        )
    (out / "index.json").write_text(
        json.dumps({"split": split, "families": list(families), "problems": rows}, indent=1) + "\n"
    )
    total = time.perf_counter() - t_all
    made, want = (
        Counter(r["family"] for r in rows),
        Counter(families[i % len(families)] for i in range(start, start + n)),
    )
    print(f"{len(rows)}/{n} problems in {total:.0f} s, load {os.getloadavg()[0]:.1f}:")
    for f in sorted(want):
        print(f"  {f:8s} {made[f]:3d}/{want[f]}")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", choices=sorted(SPLITS), default="dev")
    ap.add_argument("--n", type=int, default=50, help="problems (indices start .. start+n-1)")
    ap.add_argument("--start", type=int, default=0, help="first problem index")
    ap.add_argument("--families", default=None, help="comma-separated subset of the cycle")
    ap.add_argument("--out", required=True, help="writes OUT/problems, OUT/meshes, OUT/index.json")
    args = ap.parse_args(argv)
    fams = FAMILIES if args.families is None else tuple(args.families.split(","))
    bad = [f for f in fams if f not in set(FAMILIES)]
    if bad or args.n < 1 or args.start < 0 or args.start + args.n > MAX_N:
        print(f"novel_problems: error: bad --families {bad} or --n/--start", file=sys.stderr)
        return 2
    warnings.filterwarnings("ignore", category=RuntimeWarning, module="trimesh")  # stable poses
    if "MJX_REORIENT_CACHE" not in os.environ:  # grasps and pieces of new meshes: a scratch cache
        os.environ["MJX_REORIENT_CACHE"] = tempfile.mkdtemp(prefix="novel_problems_")
    generate(args.split, args.n, Path(args.out), fams, args.start)
    return 0


if __name__ == "__main__":
    sys.exit(main())
