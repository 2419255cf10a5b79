"""Issue 15, scene PCE after the first plan: costs over ES's final from the ablation's plan files.

    python experiments/lazy_pce_paired.py experiments/results/2026-12-21/lazy_pce_dev A B

ROOT/CHUNK/plans (run 1: ES, scene_pce, scene_lazy, none) and ROOT/run2/CHUNK/plans (run 2:
scene_lazy_mlp, scene_lazy, none) as ``experiments/ablation.py`` wrote them; ES's final cost of
run 1 is the reference of both runs. Per arm: solved, first plan median / p90, the first plan's
cost, the cost held at the first plan + 0.25 / 0.5 / 1 / 2 s and at 2 / 5 s, each over ES's final
(medians over the problems ES solved); then paired comparisons at 2, 3 and 5 s.
"""

import glob
import json
import sys

import numpy as np

root = sys.argv[1]
chunks = sys.argv[2:] or ["A", "B"]
pat = {
    "lazy_mlp": "{p}.anytime-models/scene_lazy_mlp.plan.json",
    "lazy": "{p}.anytime-models/scene_lazy.plan.json",
    "scene": "{p}.anytime-models/scene_pce.plan.json",
    "none": "{p}.anytime-none.plan.json",
}
arms = [
    ("run1", "scene"),
    ("run1", "lazy"),
    ("run1", "none"),
    ("run2", "lazy_mlp"),
    ("run2", "lazy"),
    ("run2", "none"),
]


def load(f):
    try:
        return json.load(open(f))
    except Exception:
        return None


def at(tr, t):
    h = None
    for ti, c in tr:
        if ti <= t:
            h = c
    return h


data = {}
for c in chunks:
    for f in glob.glob(f"{root}/{c}/plans/*.es.plan.json"):
        p = f.split("/")[-1].split(".")[0]
        es = json.load(open(f))
        if es["status"] != "solved":
            continue
        row = {"es": es["cost"]}
        for run, a in arms:
            d = f"{root}/{c}" if run == "run1" else f"{root}/run2/{c}"
            row[(run, a)] = load(f"{d}/plans/" + pat[a].format(p=p))
        data[p] = row


def tr(pl):
    return (pl or {}).get("anytime") or []


print("problems with an ES plan (run 1):", len(data))
allp = []
for c in chunks:
    for f in glob.glob(f"{root}/{c}/plans/*.es.plan.json"):
        allp.append((c, f.split("/")[-1].split(".")[0]))
for run, a in arms:
    firsts = []
    for c, p in allp:
        d = f"{root}/{c}" if run == "run1" else f"{root}/run2/{c}"
        pl = load(f"{d}/plans/" + pat[a].format(p=p))
        if pl and pl["status"] == "solved":
            firsts.append(pl["first_solution_s"])
    f1 = [tr(v[(run, a)])[0][1] / v["es"] for v in data.values() if tr(v[(run, a)])]
    cells = []
    for dt in (0.25, 0.5, 1.0, 2.0):
        r = [
            at(tr(v[(run, a)]), tr(v[(run, a)])[0][0] + dt) / v["es"]
            for v in data.values()
            if tr(v[(run, a)])
        ]
        cells.append(f"{np.median(r):.3f}")
    abs_ = []
    for t in (2.0, 5.0):
        r = [at(tr(v[(run, a)]), t) / v["es"] for v in data.values() if at(tr(v[(run, a)]), t)]
        abs_.append(f"{np.median(r):.3f} (n {len(r)})")
    print(
        f"| {run} {a} | {len(firsts)}/{len(allp)} | {np.median(firsts):.2f} / {np.percentile(firsts, 90):.2f} | {np.median(f1):.3f} | {' / '.join(cells)} | {' / '.join(abs_)} |"
    )


def paired(x, y, t):
    r = np.array(
        [
            (at(tr(v[x]), t) / v["es"], at(tr(v[y]), t) / v["es"])
            for v in data.values()
            if at(tr(v[x]), t) and at(tr(v[y]), t)
        ]
    )
    return f"{x[0]} {x[1]} vs {y[0]} {y[1]} at {t:g} s, paired over {len(r)}: {np.median(r[:, 0]):.3f} vs {np.median(r[:, 1]):.3f} (lower on {(r[:, 0] < r[:, 1] - 1e-9).sum()}, higher on {(r[:, 0] > r[:, 1] + 1e-9).sum()})"


for t in (2.0, 3.0, 5.0):
    print(paired(("run2", "lazy_mlp"), ("run2", "lazy"), t))
    print(paired(("run2", "lazy_mlp"), ("run2", "none"), t))
    print(paired(("run1", "lazy"), ("run1", "scene"), t))
