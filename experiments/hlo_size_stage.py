"""The HLO size and lowering time of the batched planner's first stage, carrying and empty hand.

Lowers the first planner stage a ``mjx-reorient`` command reaches for both kinds (no compilation),
prints both, and exits. Usage: python experiments/hlo_size_stage.py labels --n 300 --n-test 0 \\
    --backend gpu --no-progress --chunk-size 300 --out /tmp/lab_h
"""

import sys
import time

from mjx_reorient.batch import planner_stages
from mjx_reorient.cli.main import main


def _other(name: str) -> str:
    """The same stage of the other kind (a trailing ``:1`` carrying, ``:0`` the empty hand)."""
    return name[:-1] + ("0" if name.endswith(":1") else "1")


def _lower_both(self, name, *args):
    for stage in (name, _other(name)):
        t0 = time.perf_counter()
        lowered = self._fn(stage).lower(*args)
        seconds = time.perf_counter() - t0
        text = lowered.as_text()
        print(
            f"{stage}: lower {seconds:.1f}s, HLO text {len(text) / 1e6:.2f} MB, "
            f"{text.count(chr(10))} lines",
            flush=True,
        )
    raise SystemExit(0)


planner_stages.PlannerStages.call = _lower_both
main(sys.argv[1:])
