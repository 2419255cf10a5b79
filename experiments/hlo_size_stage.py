"""The HLO size and lowering time of the batched planner's first stage, carrying and empty hand.

Lowers the first planner stage a ``mjx-reorient`` command reaches for both kinds (no compilation),
prints both, and exits. Usage: python experiments/hlo_size_stage.py labels --n 300 --n-test 0 \
    --backend gpu --no-progress --chunk-size 300 --out /tmp/lab_h
"""

import sys
import time

from mjx_reorient.batch import planner_stages


def hook(self, name, *args):
    for nm in (name, name.replace(":1", ":0") if name.endswith(":1") else name.replace(":0", ":1")):
        t0 = time.perf_counter()
        lo = self._fn(nm).lower(*args)
        t1 = time.perf_counter()
        txt = lo.as_text()
        print(
            f"{nm}: lower {t1 - t0:.1f}s, HLO text {len(txt) / 1e6:.2f} MB, ops {txt.count(chr(10))} lines",
            flush=True,
        )
    raise SystemExit(0)


planner_stages.PlannerStages.call = hook
from mjx_reorient.cli.main import main

main(sys.argv[1:])
