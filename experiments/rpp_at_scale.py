"""Issue 15 item 3 at scale: the fast RPP's pool and ES's held-out references, many processes.

    # on a many-core host (the GPU machine's 16 cores), one command per phase:
    python experiments/rpp_at_scale.py pool --seeds 0:2400 --workers 16 --out /tmp/pool --time-limit 300
    python experiments/rpp_at_scale.py refs --seeds 7000000:7001000 --workers 16 \\
        --cache out/rpp_ref/test --time-limit 150
    python -m mjx_reorient.learn.rpp_feat_train --pool /tmp/pool --pce models/paper_mlp --out M
    .venv/bin/mjx-reorient eval-rpp --model M --n 1000 --ref-cache out/rpp_ref/test

``pool`` builds :func:`~mjx_reorient.learn.rpp_pool.load_entry` for every training seed (a library
object of the ``train`` split in a cluttered scene, the solver's candidate set and grasp table,
every grasp pair's segments), ``refs`` computes ES's reference of every held-out problem
(:func:`~mjx_reorient.search.rpp_eval.cached_reference`: the direct sequence, then every candidate
with 2 x 2 grasp pairs, real planning) and its candidate features, in the file layout that
``mjx-reorient eval-rpp`` reads (``KEY.json``, ``KEY.feat.npy``, ``index_test.json``), so the
evaluation runs anywhere afterwards without planning again. Seeds are taken in order; a worker
starts no new seed after ``--time-limit`` seconds, so a phase ends inside a device call's limit
with every finished seed kept on disk. Prints one summary line (seeds done, usable, seconds).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # one BLAS thread per worker process


def _pool_one(seed: int, out: str, deadline: float):
    if time.time() > deadline:
        return seed, None, 0.0
    from mjx_reorient.learn.rpp_pool import load_entry

    t = time.perf_counter()
    e = load_entry(out, "train", seed)
    return seed, e is not None, time.perf_counter() - t


def _ref_one(seed: int, split: str, cache: str, deadline: float):
    if time.time() > deadline:
        return seed, None, 0.0
    import numpy as np

    from mjx_reorient.errors import InvalidProblem
    from mjx_reorient.learn.episodes import pool_problem
    from mjx_reorient.learn.rpp_feat import candidate_features
    from mjx_reorient.motion.grasp_table import GraspTable
    from mjx_reorient.motion.sequence import Sequencer
    from mjx_reorient.search.rpp_eval import RefConfig, cached_reference, problem_key
    from mjx_reorient.world.placements import candidate_poses

    t = time.perf_counter()
    try:
        prob = pool_problem(seed, split)
    except InvalidProblem:
        return seed, False, time.perf_counter() - t
    key = problem_key(prob, RefConfig())
    cached_reference(prob, cache)
    fpath = Path(cache) / f"{key}.feat.npy"
    if not fpath.is_file():  # the same features eval-rpp computes when they are missing
        cands = candidate_poses(
            prob.obj, prob.start_pose, prob.goal_pose, prob.table.height, 5, 6, 0
        )
        grasps = GraspTable(Sequencer(prob), 0.07).grasps
        np.save(fpath, candidate_features(prob, cands, grasps))
    return seed, key, time.perf_counter() - t


def _seeds(spec: str) -> list[int]:
    try:
        a, b = (int(x) for x in spec.split(":"))
    except ValueError:
        raise SystemExit(f"rpp_at_scale: error: --seeds must be A:B, got {spec!r}") from None
    if b <= a:
        raise SystemExit(f"rpp_at_scale: error: --seeds {spec}: empty range")
    return list(range(a, b))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("phase", choices=("pool", "refs"))
    ap.add_argument("--seeds", required=True, help="A:B, seeds A .. B-1")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--time-limit", type=float, default=300.0, help="no new seed after this [s]")
    ap.add_argument("--out", default="out/rpp_pool_feat", help="pool: entry folder")
    ap.add_argument("--cache", default="out/rpp_ref/test", help="refs: reference folder")
    ap.add_argument("--split", default="test", help="refs: library split of the objects")
    args = ap.parse_args(argv)
    if args.workers < 1:
        raise SystemExit("rpp_at_scale: error: --workers must be >= 1")
    seeds = _seeds(args.seeds)
    t0 = time.time()
    deadline = t0 + args.time_limit
    folder = Path(args.out if args.phase == "pool" else args.cache)
    folder.mkdir(parents=True, exist_ok=True)
    done, usable, times, index = 0, 0, [], {}
    with ProcessPoolExecutor(args.workers, mp_context=get_context("spawn")) as ex:
        if args.phase == "pool":
            futs = [ex.submit(_pool_one, s, str(folder), deadline) for s in seeds]
        else:
            futs = [ex.submit(_ref_one, s, args.split, str(folder), deadline) for s in seeds]
        for f in futs:
            seed, res, dt = f.result()
            if res is None:
                continue  # not started: out of time
            done += 1
            times.append(dt)
            if res:
                usable += 1
                if args.phase == "refs":
                    index[str(seed)] = res
    if args.phase == "refs":
        path = folder / f"index_{args.split}.json"
        old = json.loads(path.read_text()) if path.is_file() else {}
        path.write_text(json.dumps({**old, **index}))
    med = sorted(times)[len(times) // 2] if times else float("nan")
    print(
        f"rpp_at_scale {args.phase}: {done} of {len(seeds)} seeds done, {usable} usable, "
        f"median {med:.2f} s per seed, {time.time() - t0:.1f} s wall, {args.workers} workers"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
