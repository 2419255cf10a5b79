"""Cold object grasps of new meshes and grasp coverage, this tree beside a baseline tree (issue 16).

    .venv/bin/python experiments/bench_cold_grasps.py --baseline out/b16/base --out out/b16/cold.json
    .venv/bin/python experiments/bench_cold_grasps.py --baseline out/b16/base --coverage \\
        --objects box_00 mug_01 ... --out out/b16/coverage.json

``--baseline DIR`` is a checkout of the package before the change (``git archive <commit>
mjx_reorient models | tar -x -C DIR``); each measurement runs in a child process, baseline and
this tree alternating, so both see the same machine load.

Cold grasps: every mesh of ``experiments/meshes/``, ``experiments/problems/novel_dev/meshes/``
and the large meshes written here (seeded noisy / twisted / two-part primitives of about 2.5k,
5k and 10k faces, under ``--mesh-dir``). Each mesh is loaded (its CoACD pieces from a warm cache),
then ``AntipodalGraspPlanner().object_grasps`` is timed ``--repeats`` times, each with the
in-memory cache cleared and an empty on-disk cache (``$MJX_REORIENT_CACHE`` a new directory):
wall and process CPU time, the median over repeats per mesh.

Coverage (``--coverage``): every library object given x every stable placement that a hand
could close on from above (``bench_grasps.closable_from_above``, poses from ``--seed``, the
empty scene): covered when ``grasp_filter.PoseFilter.grasps_at(pose, max_grasps=1)`` finds a
grasp (hand free along the approach, collision-free IK) - issue 9's coverage benchmark.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def big_meshes(out_dir: Path) -> list[Path]:
    """Seeded meshes of about 2.5k, 5k and 10k faces (written once)."""
    import trimesh
    from fast_simplification import simplify

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for target in (2500, 5000, 10000):
        rng = np.random.default_rng(target)
        # noisy ellipsoid
        n = int(round(np.sqrt(target / 2)))
        m = trimesh.creation.uv_sphere(radius=1.0, count=[n, 2 * n])
        v = m.vertices * [0.028, 0.022, 0.045]
        k = rng.normal(size=(6, 3))
        v = v * (1.0 + 0.08 * np.sin(m.vertices @ k.T).sum(axis=1, keepdims=True) / 6)
        meshes = {"ellipsoid": trimesh.Trimesh(v, m.faces)}
        # twisted, tapered box, subdivided to the target
        b = trimesh.creation.box((0.045, 0.035, 0.12))
        while len(b.faces) < target:
            b = b.subdivide()
        vb = b.vertices.copy()
        t = (vb[:, 2] / 0.12 + 0.5) * 0.9
        c, s = np.cos(t), np.sin(t)
        vb = np.stack([c * vb[:, 0] - s * vb[:, 1], s * vb[:, 0] + c * vb[:, 1], vb[:, 2]], 1)
        vb += rng.normal(scale=0.0004, size=vb.shape)
        meshes["twisted"] = trimesh.Trimesh(vb, b.faces)
        # two closed parts in one file (a hammer: handle and head)
        sec = max(8, int(target / 80))
        handle = trimesh.creation.capsule(height=0.12, radius=0.012, count=[sec, sec])
        head = trimesh.creation.box((0.1, 0.03, 0.03))
        while len(head.faces) < target / 2:
            head = head.subdivide()
        head.apply_translation([0, 0, 0.07])
        meshes["hammer"] = trimesh.util.concatenate([handle, head])
        for name, mesh in meshes.items():
            if len(mesh.faces) > target:
                v2, f2 = simplify(
                    np.asarray(mesh.vertices, np.float32),
                    np.asarray(mesh.faces, np.int32),
                    target_count=target,
                )
                mesh = trimesh.Trimesh(v2, f2)
            p = out_dir / f"{name}_{target // 100:03d}h.obj"
            if not p.exists():
                mesh.export(p)
            paths.append(p)
    return paths


def _frozen_path(frozen: str, mesh: str) -> Path:
    return Path(frozen) / f"{Path(mesh).stem}.pkl"


def cold_child(meshes: list[str], coacd_cache: str, repeats: int, frozen: str | None) -> list[dict]:
    """In a child process: load every mesh (warm CoACD), time cold object grasps.

    With ``frozen``, the objects (mesh, collision pieces, mass) are read from pickles there,
    written by the first tree that loads them, so both trees see the same pieces."""
    import pickle

    os.environ["MJX_REORIENT_CACHE"] = coacd_cache
    from mjx_reorient.motion import grasps
    from mjx_reorient.world import objects

    objs = []
    for m in meshes:
        f = _frozen_path(frozen, m) if frozen else None
        if f is not None and f.exists():
            objs.append(pickle.loads(f.read_bytes()))
            continue
        objs.append(objects.load_mesh_object(m))
        if f is not None:
            f.parent.mkdir(parents=True, exist_ok=True)
            f.write_bytes(pickle.dumps(objs[-1]))
    grasps.GraspConfig()  # reads the hand's geometry, once per process as in any solve
    rows = []
    if repeats <= 0:
        return rows
    for path, obj in zip(meshes, objs, strict=True):
        wall, cpu, n = [], [], None
        for _ in range(repeats):
            os.environ["MJX_REORIENT_CACHE"] = tempfile.mkdtemp(prefix="b16cold.")
            grasps._OBJECT_CACHE.clear()
            t0, c0 = time.perf_counter(), time.process_time()
            n = len(grasps.AntipodalGraspPlanner().object_grasps(obj))
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        rows.append(
            {
                "mesh": path,
                "faces": int(len(obj.mesh.faces)),
                "pieces": len(obj.hulls),
                "grasps": n,
                "wall_s": statistics.median(wall),
                "cpu_s": statistics.median(cpu),
            }
        )
    return rows


def coverage_child(names: list[str], seed: int) -> list[dict]:
    """In a child process: issue 9's coverage over ``names`` (empty scene)."""
    sys.path.insert(0, str(HERE))
    from bench_grasps import coverage_poses

    from mjx_reorient.motion import grasp_filter, grasps
    from mjx_reorient.world import library, placements
    from mjx_reorient.world.problem import Problem, Table

    cfg = grasps.GraspConfig()
    rows = []
    for name in names:
        i = library.library_names().index(name)
        obj = library.load_library_object(name)
        t0 = time.perf_counter()
        n = len(grasps.object_grasps(obj, cfg))
        t_obj = time.perf_counter() - t0
        sp = placements.stable_placements(obj)
        for k, pose in coverage_poses(obj, sp, seed, i):
            prob = Problem(obj=obj, start_pose=pose, goal_pose=pose, table=Table())
            got = grasp_filter.PoseFilter(prob, obj, cfg).grasps_at(pose, max_grasps=1)
            rows.append(
                {"object": name, "placement": k, "covered": len(got) > 0, "grasps": n, "s": t_obj}
            )
    return rows


def problems_child(paths: list[str], frozen: str | None) -> list[dict]:
    """In a child process: whether each problem's start and goal have a usable grasp (hand free,
    collision-free IK), the problem's object replaced by its frozen pickle when there is one."""
    import dataclasses
    import pickle

    from mjx_reorient.motion import grasp_filter, grasps
    from mjx_reorient.world.problem import load_problem

    rows = []
    for path in paths:
        prob = load_problem(path, validate=False)
        stem = Path(json.loads(Path(path).read_text())["object"].get("mesh", "")).stem
        f = _frozen_path(frozen, stem) if frozen and stem else None
        if f is not None and f.exists():
            prob = dataclasses.replace(prob, obj=pickle.loads(f.read_bytes()))
        pf = grasp_filter.PoseFilter(prob, prob.obj, grasps.GraspConfig())
        ends = [len(pf.grasps_at(p, max_grasps=1)) > 0 for p in (prob.start_pose, prob.goal_pose)]
        rows.append({"problem": path, "mesh": stem, "start": ends[0], "goal": ends[1]})
    return rows


def _run_child(tree: Path | None, args: list[str]) -> list[dict]:
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = str(tree.resolve())
    out = subprocess.run(
        [sys.executable, __file__, "--child", *args],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    if out.returncode != 0:
        raise SystemExit(f"child {args[:3]}... failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def summarize(result: dict) -> str:
    """Markdown tables of a result file: cold time by face count, coverage."""
    lines = []
    if "cold" in result:
        rows = result["cold"]
        bins = [(0, 500), (500, 2000), (2000, 6000), (6000, 10001)]
        lines.append(
            "| faces | meshes | tree | grasps (median) | wall s: median / max | CPU s: median / max |"
        )
        lines.append("|---|---|---|---|---|---|")
        for lo, hi in [*bins, (0, 10001)]:
            for k, v in rows.items():
                sel = [r for r in v if lo <= r["faces"] < hi]
                if not sel:
                    continue
                w = [r["wall_s"] for r in sel]
                c = [r["cpu_s"] for r in sel]
                g = statistics.median(r["grasps"] for r in sel)
                label = "all" if (lo, hi) == (0, 10001) else f"{lo}-{hi - 1}"
                lines.append(
                    f"| {label} | {len(sel)} | {k} | {g:.0f} | {statistics.median(w):.3f} / "
                    f"{max(w):.3f} | {statistics.median(c):.3f} / {max(c):.3f} |"
                )
        if "before" in rows:
            ratio = [
                b["cpu_s"] / a["cpu_s"] for b, a in zip(rows["before"], rows["after"], strict=True)
            ]
            wr = [
                b["wall_s"] / a["wall_s"]
                for b, a in zip(rows["before"], rows["after"], strict=True)
            ]
            kept = [
                a["grasps"] / max(b["grasps"], 1)
                for b, a in zip(rows["before"], rows["after"], strict=True)
            ]
            lines.append(
                f"\nbefore / after per mesh: CPU x{statistics.median(ratio):.1f} (median; "
                f"min x{min(ratio):.1f}), wall x{statistics.median(wr):.1f}; grasps after / before: "
                f"median {statistics.median(kept):.2f}, min {min(kept):.2f}"
            )
    if "problems" in result:
        for k, v in result["problems"].items():
            ends = sum(r["start"] + r["goal"] for r in v)
            both = sum(r["start"] and r["goal"] for r in v)
            lines.append(
                f"problem ends with a usable grasp, {k}: {ends} / {2 * len(v)}; problems with both: "
                f"{both} / {len(v)}; missing: {[(Path(r['problem']).stem, r['start'], r['goal']) for r in v if not (r['start'] and r['goal'])]}"
            )
    if "coverage" in result:
        for k, v in result["coverage"].items():
            unc = sorted({(r["object"], r["placement"]) for r in v["rows"] if not r["covered"]})
            lines.append(
                f"coverage {k}: {v['covered']} / {v['poses']} "
                f"({100 * v['covered'] / max(v['poses'], 1):.1f}%); uncovered: {unc}"
            )
    lines.append(f"load average (1 min) during the run: {result.get('loadavg_1min')}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, required=False, help="tree of the baseline package")
    ap.add_argument("--out", type=Path, default=Path("out/b16/cold.json"))
    ap.add_argument("--mesh-dir", type=Path, default=Path("out/b16/meshes_big"))
    ap.add_argument("--coacd-cache", default="out/b16/cache_warm")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--baseline-repeats", type=int, default=1, help="repeats of the baseline tree")
    ap.add_argument("--novel-every", type=int, default=1, help="every n-th novel_dev mesh")
    ap.add_argument("--coverage", action="store_true")
    ap.add_argument("--problems", type=Path, default=None, help="grasp coverage of problem files")
    ap.add_argument("--objects", nargs="*", default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chunk", type=int, default=6, help="meshes or objects per child process")
    ap.add_argument(
        "--frozen",
        default=None,
        help="directory of pickled objects: the baseline tree loads each mesh once, both trees "
        "time the same pieces (default: each tree loads the mesh with its own decomposition)",
    )
    ap.add_argument("--summarize", type=Path, default=None, help="print the tables of a result")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--meshes", nargs="*", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.summarize is not None:
        print(summarize(json.loads(args.summarize.read_text())))
        return
    if args.child:
        if args.problems is not None:
            rows = problems_child(args.objects, args.frozen)
        elif args.coverage:
            rows = coverage_child(args.objects, args.seed)
        else:
            rows = cold_child(
                args.meshes, str(Path(args.coacd_cache).resolve()), args.repeats, args.frozen
            )
        print(json.dumps(rows))
        return
    trees = {"after": None}
    if args.baseline is not None:
        trees = {"before": args.baseline, "after": None}
    load = [os.getloadavg()]
    result = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "command": " ".join(sys.argv),
    }
    if args.problems is not None:
        paths = sorted(str(p.resolve()) for p in args.problems.glob("*.json"))
        extra = ["--frozen", str(Path(args.frozen).resolve())] if args.frozen else []
        rows = {k: [] for k in trees}
        for a in range(0, len(paths), args.chunk):
            group = paths[a : a + args.chunk]
            for k, tree in trees.items():
                rows[k] += _run_child(
                    tree, ["--problems", str(args.problems), *extra, "--objects", *group]
                )
            load.append(os.getloadavg())
            print(
                group[-1],
                {k: sum(r["start"] + r["goal"] for r in v) for k, v in rows.items()},
                flush=True,
            )
        result["problems"] = rows
    elif args.coverage:
        from mjx_reorient.world import library

        names = args.objects or library.library_names()
        rows = {k: [] for k in trees}
        for a in range(0, len(names), args.chunk):  # alternate the trees, a few objects each
            group = names[a : a + args.chunk]
            for k, tree in trees.items():
                rows[k] += _run_child(
                    tree, ["--coverage", "--seed", str(args.seed), "--objects", *group]
                )
            load.append(os.getloadavg())
            print(group[-1], {k: sum(r["covered"] for r in v) for k, v in rows.items()}, flush=True)
        result["coverage"] = {
            k: {"covered": sum(r["covered"] for r in v), "poses": len(v), "rows": v}
            for k, v in rows.items()
        }
    else:
        ext = (".obj", ".stl", ".ply")
        novel = sorted(
            p for p in (HERE / "problems" / "novel_dev" / "meshes").iterdir() if p.suffix in ext
        )
        meshes = (
            sorted(str(p) for p in (HERE / "meshes").iterdir() if p.suffix in ext)
            + [str(p) for p in novel[:: args.novel_every]]
            + [str(p) for p in big_meshes(args.mesh_dir)]
        )
        # Decompose once per mesh (a warm cache; with --frozen by the first tree, pickled)
        first = next(iter(trees.values())) if args.frozen else None
        common = ["--coacd-cache", args.coacd_cache]
        if args.frozen:
            common += ["--frozen", str(Path(args.frozen).resolve())]
        _run_child(first, ["--meshes", *meshes, "--repeats", "0", *common])
        rows = {k: [] for k in trees}
        for a in range(0, len(meshes), args.chunk):
            group = meshes[a : a + args.chunk]
            for k, tree in trees.items():
                rows[k] += _run_child(
                    tree,
                    [
                        "--meshes",
                        *group,
                        "--repeats",
                        str(args.baseline_repeats if k == "before" else args.repeats),
                        *common,
                    ],
                )
            load.append(os.getloadavg())
            print(json.dumps({k: v[-1] for k, v in rows.items()}), flush=True)
        result["cold"] = rows
    result["loadavg_1min"] = {"min": min(x[0] for x in load), "max": max(x[0] for x in load)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(summarize(result))


if __name__ == "__main__":
    main()
