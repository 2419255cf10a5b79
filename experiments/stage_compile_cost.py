"""Lowering and compile cost of every batched-planner stage one ``mjx-reorient`` command compiles.

For each new stage signature (``PlannerStages.call``) it prints the stage, the seconds spent
tracing + lowering, the HLO text size (MB, lines), the seconds XLA's compile took, and at the
end the counts per stage kind and the command's wall time. ``STAGE_LIMIT=k`` (environment) stops
the command after the k-th compilation (rc 3), to bound a slow run. ``REAL_CALL=1`` times the
planner's own ``call`` instead (the on-disk stage cache included: a warm run's "compile" is the
load of the stored stage; lowering and HLO size are not split out then). Usage:

    MJX_REORIENT_JAX_CACHE=off python experiments/stage_compile_cost.py labels --n 100 \\
        --n-test 0 --backend gpu --no-progress --chunk-size 100 --out /tmp/lab_c
"""

import collections
import os
import sys
import time

import jax
import numpy as np

from mjx_reorient.batch import planner_stages
from mjx_reorient.cli.main import main

LIMIT = int(os.environ.get("STAGE_LIMIT", "0"))
rows: list = []
_real = planner_stages.PlannerStages.call


def _timed_real_call(self, name, *args):
    out, compile_s = _real(self, name, *args)
    if compile_s > 0:
        rows.append((name, 0.0, compile_s, 0.0))
        print(f"stage {name}: compile or load {compile_s:.2f} s (real call)", flush=True)
        if LIMIT and len(rows) >= LIMIT:
            _summary(None)
            os._exit(3)  # the CLI may catch SystemExit
    return out, compile_s


def _call(self, name, *args):
    leaves, treedef = jax.tree_util.tree_flatten(args)
    sig = (name, treedef, tuple((np.shape(x), str(getattr(x, "dtype", type(x)))) for x in leaves))
    if sig not in self._compiled:
        t0 = time.perf_counter()
        lowered = self._fn(name).lower(*args)
        t1 = time.perf_counter()
        text = lowered.as_text()
        t2 = time.perf_counter()
        self._compiled[sig] = lowered.compile()
        t3 = time.perf_counter()
        self.compile_s += t3 - t0 - (t2 - t1)
        rows.append((name, t1 - t0, t3 - t2, len(text) / 1e6))
        print(
            f"stage {name}: lower {t1 - t0:.1f} s, HLO {len(text) / 1e6:.2f} MB "
            f"{text.count(chr(10))} lines, compile {t3 - t2:.1f} s, queue {np.shape(leaves[0])}",
            flush=True,
        )
        if LIMIT and len(rows) >= LIMIT:
            _summary(None)
            os._exit(3)  # the CLI may catch SystemExit
        return self._compiled[sig](*args), t3 - t0 - (t2 - t1)
    return self._compiled[sig](*args), 0.0


def _summary(rc):
    by = collections.defaultdict(lambda: [0, 0.0, 0.0])
    for name, lo, co, _ in rows:
        k = by[name.split(":")[0]]
        k[0] += 1
        k[1] += lo
        k[2] += co
    print(
        f"rc {rc} wall {time.perf_counter() - T0:.1f} s compiles {len(rows)} "
        f"lower {sum(r[1] for r in rows):.1f} s compile {sum(r[2] for r in rows):.1f} s",
        {k: (v[0], round(v[1], 1), round(v[2], 1)) for k, v in by.items()},
        flush=True,
    )


planner_stages.PlannerStages.call = _timed_real_call if os.environ.get("REAL_CALL") else _call
T0 = time.perf_counter()
_summary(main(sys.argv[1:]))
