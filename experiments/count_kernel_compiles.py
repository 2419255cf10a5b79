"""Print every compilation of the batched planner's stages during one ``mjx-reorient`` command.

Usage: python experiments/count_kernel_compiles.py labels --n 300 --n-test 0 --backend gpu \\
    --no-progress --chunk-size 300 --out /tmp/lab_k
(``--backend gpu`` runs the sphere kernel on whatever JAX device there is, the CPU included.)
"""

import collections
import sys
import time

import jax
import numpy as np

from mjx_reorient.batch import planner_stages
from mjx_reorient.cli.main import main

counts: collections.Counter = collections.Counter()
seconds: collections.defaultdict = collections.defaultdict(float)
_call = planner_stages.PlannerStages.call


def _counting_call(self, name, *args):
    out, compile_s = _call(self, name, *args)
    if compile_s > 0:
        stage = name.split(":")[0]
        counts[stage] += 1
        seconds[stage] += compile_s
        shapes = [np.shape(x) for x in jax.tree_util.tree_leaves(args)][:6]
        print(f"compile {name} {compile_s:.1f}s shapes={shapes}", flush=True)
    return out, compile_s


planner_stages.PlannerStages.call = _counting_call
t0 = time.perf_counter()
rc = main(sys.argv[1:])
print(
    f"rc {rc} wall {time.perf_counter() - t0:.1f} s",
    dict(counts),
    {k: round(v, 1) for k, v in seconds.items()},
)
