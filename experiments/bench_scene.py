"""Time building a problem's scene and its candidate set (issue 2's measurement).

    python experiments/bench_scene.py --seeds 30

For each seed: sample a problem (library object, start/goal, clutter), compile its MuJoCo scene,
compute its reorientation candidates (stable placements are computed fresh, caches cleared), and
put the scene on MJX once (first seed only, it is slow on CPU). Prints medians and 90th percentiles.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")

import numpy as np  # noqa: E402

from mjx_reorient import placements  # noqa: E402
from mjx_reorient.world import objects
from mjx_reorient.world.problem import sample_problem  # noqa: E402
from mjx_reorient.world.scene import Scene  # noqa: E402


def _clear_caches() -> None:
    for mod in (objects, placements):
        for name in dir(mod):
            fn = getattr(mod, name)
            if hasattr(fn, "cache_clear"):
                fn.cache_clear()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--mjx", action="store_true", help="also time mjx.put_model on the first scene")
    ap.add_argument("--out", default=None, help="write the numbers as JSON here")
    args = ap.parse_args()
    rows = {"sample_problem": [], "scene_compile": [], "candidates": [], "total": []}
    for seed in range(args.seeds):
        _clear_caches()
        t0 = time.perf_counter()
        prob = sample_problem(seed)
        t1 = time.perf_counter()
        scene = Scene(prob)
        t2 = time.perf_counter()
        cands = placements.candidate_poses(
            prob.obj, prob.start_pose, prob.goal_pose, prob.table.height
        )
        t3 = time.perf_counter()
        assert len(cands) >= 2 and scene.model.nbody > 10
        for k, v in zip(rows, (t1 - t0, t2 - t1, t3 - t2, t3 - t0), strict=True):
            rows[k].append(v)
    out = {
        k: {"median_ms": 1e3 * float(np.median(v)), "p90_ms": 1e3 * float(np.percentile(v, 90))}
        for k, v in rows.items()
    }
    if args.mjx:
        from mujoco import mjx

        t = time.perf_counter()
        mjx.put_model(Scene(sample_problem(0)).model)
        out["mjx_put_model_ms"] = 1e3 * (time.perf_counter() - t)
    out["machine"] = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    out["seeds"] = args.seeds
    print(f"{'stage':<16} {'median ms':>10} {'p90 ms':>10}")
    for k in rows:
        print(f"{k:<16} {out[k]['median_ms']:>10.1f} {out[k]['p90_ms']:>10.1f}")
    if "mjx_put_model_ms" in out:
        print(f"mjx.put_model: {out['mjx_put_model_ms']:.0f} ms")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
