"""The rest check's static shortcut (motion/at_rest.py ``STATIC_MARGIN``) against always simulating.

    MJX_REORIENT_CACHE=off .venv/bin/python experiments/bench_rest_static.py \\
        experiments/problems/novel_dev/problems experiments/problems/novel_dev2/problems

For the start and the goal of every problem: the settle cold (no memo, no disk cache, the object's
MuJoCo model compiled anew) with ``static=False`` and with the shortcut, in alternating order, the
time of each, whether their verdicts (``at_rest()``) agree, and the margin. Prints the medians, the
share decided statically and every disagreement (there must be none).
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

from mjx_reorient.errors import ReorientError
from mjx_reorient.motion import at_rest
from mjx_reorient.world.problem import load_problem


def _cold(obj, pose, h, static):
    at_rest._MEMO.clear()
    at_rest._model.cache_clear()
    t = time.perf_counter()
    r = at_rest.settle(obj, pose, h, static=static)
    return r, time.perf_counter() - t


def main(dirs: list[str]) -> int:
    at_rest._scene_options()
    sim_t, fast_t, n_static, bad = [], [], 0, []
    for i, f in enumerate(sorted(f for d in dirs for f in Path(d).glob("*.json"))):
        try:
            p = load_problem(f)
        except ReorientError:
            continue
        for end, pose in (("start", p.start_pose), ("goal", p.goal_pose)):
            order = (False, True) if i % 2 == 0 else (True, False)
            got = {s: _cold(p.obj, pose, p.table.height, s) for s in order}
            (rs, ts), (rf, tf) = got[False], got[True]
            sim_t.append(ts)
            fast_t.append(tf)
            n_static += rf.method == "static"
            if rs.at_rest() != rf.at_rest():
                bad.append(f"{f.stem} {end}: simulated {rs.describe()}, shortcut {rf.method}")
    med = statistics.median
    print(
        f"{len(sim_t)} poses: always simulated median {med(sim_t) * 1e3:.1f} ms "
        f"(p90 {statistics.quantiles(sim_t, n=10)[-1] * 1e3:.1f}), with the shortcut "
        f"{med(fast_t) * 1e3:.1f} ms (p90 {statistics.quantiles(fast_t, n=10)[-1] * 1e3:.1f}); "
        f"decided statically {n_static}/{len(sim_t)}; verdicts that differ: {len(bad)}"
    )
    print("\n".join(bad))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
