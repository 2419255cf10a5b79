"""Issue 15, session 7: batched prediction time of several exported PCEs in one process, side by
side (the shipped model as the baseline), on the held-out labels' features.

    .venv/bin/python experiments/bench_pce_speed.py models/default out/pce_small/model \\
        --labels out/e15/labels_unseen --repeats 50 --rounds 5

Each round times every model once (median of ``--repeats`` calls over all rows after a warm-up,
``pce_eval._time_ms``), models interleaved so that a change of load hits them alike; the figure
per model is the median over rounds. Prints one JSON object (load average before and after).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    from mjx_reorient.batch.label_features import load_features
    from mjx_reorient.learn.infer import load_model
    from mjx_reorient.learn.pce_eval import _time_ms

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("models", nargs="+", help="exported model folders")
    ap.add_argument("--labels", default="out/e15/labels_unseen")
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    load0 = Path("/proc/loadavg").read_text().split()[:3]
    x = load_features(args.labels, "test").x
    fns = {}
    for d in args.models:
        m = load_model(d)
        net = json.loads((Path(d) / "model.json").read_text())["networks"]["pce"]
        fns[d] = (m.pce, net.get("hidden"))
    per = {d: [] for d in fns}
    for _ in range(args.rounds):
        for d, (fn, _) in fns.items():
            per[d].append(_time_ms(fn, x, args.repeats) * 1e3 / len(x))
    out = {
        "rows": int(len(x)),
        "repeats": args.repeats,
        "rounds": args.rounds,
        "loadavg_before": load0,
        "models": {
            d: {
                "hidden": fns[d][1],
                "us_per_prediction": float(np.median(v)),
                "rounds_us": [round(t, 3) for t in v],
            }
            for d, v in per.items()
        },
        "loadavg_after": Path("/proc/loadavg").read_text().split()[:3],
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
