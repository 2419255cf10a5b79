"""Issue 17 session 7: the goal settle with shorter stillness windows (time and drift against the default).

MJX_REORIENT_CACHE=<dir> .venv/bin/python experiments/issue17_s7_settle_variants.py DIR [DIR ...]
"""

import math
import statistics
import sys
import time
from pathlib import Path

from mjx_reorient.motion import at_rest
from mjx_reorient.world.problem import load_problem

at_rest._scene_options()
at_rest.read_npz = lambda *a, **k: None
at_rest.write_npz = lambda *a, **k: None
variants = {
    "default": dict(),
    "min0.2": dict(min_time=0.2),
    "min0.15_still0.05": dict(min_time=0.15, still_time=0.05),
}
res = {k: [] for k in variants}
tm = {k: [] for k in variants}
names = []
for d in sys.argv[1:]:
    for f in sorted(Path(d).glob("*.json")):
        try:
            p = load_problem(f)
        except Exception:
            continue
        names.append(f.stem)
        for k, kw in variants.items():
            at_rest._MEMO.clear()
            at_rest._model.cache_clear()
            t = time.perf_counter()
            r = at_rest.settle(p.obj, p.goal_pose, p.table.height, **kw)
            tm[k].append(time.perf_counter() - t)
            res[k].append((math.degrees(r.rot_drift), r.pos_drift * 1e3, r.at_rest()))
for k in variants:
    diff = max(abs(a[0] - b[0]) for a, b in zip(res[k], res["default"], strict=True))
    flips = [n for n, a, b in zip(names, res[k], res["default"], strict=True) if a[2] != b[2]]
    print(
        k,
        f"median {statistics.median(tm[k]) * 1e3:.1f} ms p90 {statistics.quantiles(tm[k], n=10)[-1] * 1e3:.1f}",
        f"max |d rot| {diff:.2f} deg flips {flips}",
    )
print("refused", [n for n, a in zip(names, res["default"], strict=True) if not a[2]])
