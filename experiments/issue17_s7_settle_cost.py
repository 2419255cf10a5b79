"""Issue 17 session 7: the cold cost of the goal (and start) settle of motion/at_rest.py per problem.

MJX_REORIENT_CACHE=off .venv/bin/python experiments/issue17_s7_settle_cost.py DIR [DIR ...]
"""

import statistics
import sys
import time
from pathlib import Path

from mjx_reorient.motion import at_rest
from mjx_reorient.world.problem import load_problem

at_rest._scene_options()
g, s = [], []
for d in sys.argv[1:]:
    for f in sorted(Path(d).glob("*.json")):
        try:
            p = load_problem(f)
        except Exception:
            continue
        at_rest._MEMO.clear()
        at_rest._model.cache_clear()
        t = time.perf_counter()
        at_rest.settle(p.obj, p.goal_pose, p.table.height)
        t1 = time.perf_counter()
        at_rest.settle(p.obj, p.start_pose, p.table.height)
        t2 = time.perf_counter()
        g.append(t1 - t)
        s.append(t2 - t1)
q = statistics.quantiles
print(
    f"n={len(g)} goal settle (cold: object model compiled, no cache) median {statistics.median(g) * 1e3:.1f} ms p90 {q(g, n=10)[-1] * 1e3:.1f} max {max(g) * 1e3:.1f}; start (after) median {statistics.median(s) * 1e3:.1f} p90 {q(s, n=10)[-1] * 1e3:.1f}"
)
