"""Solver-domain labels vs direct Sequencer plans of the same segments (issue 10, item 1).

Samples queries (``batch.queries``), labels them with ``batch.segment_labels`` (batched JAX IK,
batched RRT-Connect on MuJoCo C) and plans each again with ``motion.sequence.Sequencer`` (mink IK,
OMPL), then prints feasibility rates, costs and paired differences as JSON.

    python experiments/labels_vs_sequencer.py --scenes 0 2 3 --n 120 --out result.json
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from mjx_reorient.batch import queries, segment_labels
from mjx_reorient.batch.planner_config import BatchedPlannerConfig
from mjx_reorient.motion import costs
from mjx_reorient.motion.sequence import SequenceConfig, Sequencer
from mjx_reorient.world.library import library_split


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, nargs="+", default=[0, 2, 3])
    ap.add_argument("--n", type=int, default=120)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    ss = queries.SceneSet(a.scenes, library_split("train"))
    lab = segment_labels.SegmentLabeller(
        ss, SequenceConfig(), BatchedPlannerConfig(batch_size=64), 8, a.seed
    )
    q = queries.sample_queries(ss, a.seed, np.arange(a.n))
    t0 = time.perf_counter()
    out = lab.label(q)
    t_lab = time.perf_counter() - t0
    sqs = [Sequencer(sc.problem) for sc in ss.scenes]
    seq = np.full(a.n, costs.FAIL_COST)
    plannable = np.zeros(a.n, bool)
    t0 = time.perf_counter()
    for r in range(a.n):
        sq, poses = sqs[q.scene_id[r]], ss.scenes[q.scene_id[r]].poses
        k = q.kind[r]
        if k == queries.FREE_HOME:
            seg = sq.pick(("h", r), sq.q_start, poses[q.pose_b[r]], q.goal_tcp[r], retreat=False)
        elif k == queries.FREE_REGRASP and np.isfinite(out["q_start"][r]).all():
            seg = sq.pick(
                ("r", r), out["q_start"][r], poses[q.pose_b[r]], q.goal_tcp[r], retreat=True
            )
        elif k == queries.CARRY:
            sq._free(poses[q.pose_a[r]])
            ik = sq._ik(q.start_tcp[r], sq.q_start)
            plannable[r] = True
            if not ik.success:
                continue
            seg = sq.place(
                ("c", r), ik.q, poses[q.pose_a[r]], q.start_tcp[r], q.width[r],
                poses[q.pose_b[r]], bool(q.final_retreat[r]),
            )  # fmt: skip
        else:
            continue
        plannable[r] = True
        seq[r] = seg.cost
    t_seq = time.perf_counter() - t0
    ours, theirs = out["cost"][plannable], seq[plannable]
    a_ok, b_ok = ours < costs.FAIL_COST, theirs < costs.FAIL_COST
    both = a_ok & b_ok
    res = {
        "scenes": a.scenes,
        "objects": [sc.object_name for sc in ss.scenes],
        "n_queries": a.n,
        "n_compared": int(plannable.sum()),
        "success_labels": float(a_ok.mean()),
        "success_sequencer": float(b_ok.mean()),
        "feasibility_agreement": float((a_ok == b_ok).mean()),
        "n_both": int(both.sum()),
        "mean_cost_both": [float(ours[both].mean()), float(theirs[both].mean())],
        "median_cost_both": [float(np.median(ours[both])), float(np.median(theirs[both]))],
        "median_abs_paired_diff": float(np.median(np.abs(ours[both] - theirs[both]))),
        "mean_cost_all": [float(ours.mean()), float(theirs.mean())],
        "seconds": {"labels": t_lab, "sequencer": t_seq},
    }
    print(json.dumps(res, indent=2))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
