"""Issue 15 item 2, session 8: why do the held-out labels' straight pieces fail?

For the free-hand straight-piece failures (approach, retreat) of a labels folder's test split,
replays the label pipeline's own piece from its stored configuration (``q_goal`` for an approach,
``q_start`` for a retreat) with its own code (``ik_jax.straight``, ``check_path``) and says whether
the IK along the line failed (no convergence or a joint jump) or the path collided; the same for
a sample of feasible segments (which must all pass). JSON to stdout.

    nice -n 10 .venv/bin/python experiments/s8_piece_causes.py out/e15/labels_unseen2
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np


def main() -> None:
    from mjx_reorient.batch import label_features as lf
    from mjx_reorient.batch.segment_labels import STAGES, _translate_local
    from mjx_reorient.batch.segment_pieces import SegmentPieces
    from mjx_reorient.geometry import pose_to_matrix
    from mjx_reorient.motion import costs
    from mjx_reorient.motion.sequence import SequenceConfig
    from mjx_reorient.world.problem import SampleConfig, sample_problem

    d = Path(sys.argv[1])
    lab, _ = lf.load_rows(d, "test")
    cfg = json.loads((d / "config.json").read_text())["config"]
    scenes = lf._scenes(d, cfg)
    st, kind = lab["stage"], lab["kind"]
    app, ret, okk = STAGES.index("approach"), STAGES.index("retreat"), STAGES.index("ok")
    rows = np.flatnonzero(((st == app) | (st == ret) | ((st == okk) & (kind == 1))) & (kind >= 0))
    sids = sorted({int(s) for s in lab["scene_id"][rows]})
    geo = lf.scene_geometries(d, sids)
    fake = SimpleNamespace(scenes=[])
    index = {}
    for s in sids:
        prob = sample_problem(
            int(scenes[s]["seed"]),
            SampleConfig(n_clutter=int(cfg["n_clutter"])),
            object_name=scenes[s]["object"],
        )
        index[s] = len(fake.scenes)
        fake.scenes.append(SimpleNamespace(problem=prob, poses=geo[s][1], grasps_obj=None))
    seq = SequenceConfig()
    timing = {}
    sp = SegmentPieces(fake, seq, int(cfg["ik_seeds"]), int(cfg["seed"]), timing)
    out = {}
    for name, sel in (
        ("approach", st[rows] == app),
        ("retreat", st[rows] == ret),
        ("ok regrasp (retreat passes)", st[rows] == okk),
    ):
        r = rows[sel]
        if name == "approach":
            q0 = lab["q_goal"][r]
            t = pose_to_matrix(lab["goal_pose"][r])
        else:
            q0 = lab["q_start"][r]
            t = pose_to_matrix(lab["start_pose"][r])
        good = np.isfinite(q0).all(1)
        r, q0, t = r[good], q0[good], t[good]
        tt = _translate_local(
            t, -seq.approach_distance if name == "approach" else -seq.retreat_distance
        )
        from_tcp = sp._fk(q0)
        dist = np.linalg.norm(tt[:, :3, 3] - from_tcp[:, :3, 3], axis=1)
        n = np.maximum(1, np.ceil(dist / seq.cartesian_step)).astype(np.int32)
        from mjx_reorient.batch.segment_pieces import bucket
        from mjx_reorient.world import robot

        b = bucket(len(r))
        qp = np.concatenate([q0, np.tile(robot.HOME_Q, (b - len(r), 1))])
        tp = np.concatenate([tt, np.tile(np.eye(4), (b - len(r), 1, 1))])
        npad = np.concatenate([n, np.ones(b - len(r), np.int32)])
        path, ok = sp._straight(
            sp.arm,
            qp,
            tp,
            npad,
            k_max=int(n.max()),
            max_joint_jump=float(seq.max_joint_jump),
            cfg=sp.ik_cfg,
        )
        path, ok = np.asarray(path)[: len(r)].astype(float), np.asarray(ok)[: len(r)]
        coll = np.zeros(len(r), bool)
        end_coll = np.zeros(len(r), bool)
        for j, row in enumerate(r):
            if not ok[j]:
                continue
            s = int(lab["scene_id"][row])
            ck = sp.checkers[sp.ck_index[(index[s], int(lab["pose_b"][row]))]]
            p = costs.resample_path(path[j, : n[j] + 1])
            coll[j] = not ck.check_path(p)
            end_coll[j] = not ck.is_valid(p[-1], exact=True) if coll[j] else False
        out[name] = {
            "rows": int(len(r)),
            "ik_line_fails": int((~ok).sum()),
            "collides": int(coll.sum()),
            "collides_at_far_end": int(end_coll.sum()),
            "passes": int((ok & ~coll).sum()),
        }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
