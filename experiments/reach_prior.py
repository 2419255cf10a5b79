"""Issue 15: a reachability prior for the grasp selection (labels, training, held-out evaluation).

    .venv/bin/python experiments/reach_prior.py label --seeds 90000 90060 --out out/reach/labels.npz
    .venv/bin/python experiments/reach_prior.py fit out/reach/labels.npz --out models/reach_prior.npz

``label``: procedurally sampled problems (``sample_problem(seed)``, library objects, seeds 90,000+,
none of ``novel_test``), the solver's own grasp table (``GraspTable`` of a default ``Sequencer``):
at the start, the goal and ``--cands`` candidate poses of the solver's set, the masked grasps
best first by the per-pose quality (the list ``PoseFilter.select`` walks), the first ``--top``
of them, each solved by the filter's own collision-free IK (``PoseFilter.reachable``: from
``robot_q``, then with restarts for the rest). Label per grasp: 2 reachable from ``robot_q``,
1 only with restarts, 0 not at all; with the TCP (4x4, world = robot base frame) and its order.

``fit``: splits by object (held-out objects and seeds: every 4th object name of the library is
test), prints AUC / accuracy of the constant, the geometric heuristic
(:func:`mjx_reorient.motion.reach_prior.geometric_score`) and a logistic regression on
:func:`~mjx_reorient.motion.reach_prior.features`, and the IK solves a selection of ``k`` would
make with each order (replayed on the labels), then writes the weights (trained on all labels
of the train split) to ``--out``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mjx_reorient.motion import reach_prior as rp  # noqa: E402


def label(args) -> int:
    from mjx_reorient.errors import InvalidProblem
    from mjx_reorient.motion.grasp_table import GraspTable
    from mjx_reorient.motion.sequence import Sequencer
    from mjx_reorient.world.placements import candidate_poses
    from mjx_reorient.world.problem import sample_problem
    from mjx_reorient.world.robot import FINGER_MAX

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    keys = ("tcp", "label", "order", "seed", "pose", "obj", "t", "clear", "wrist")
    acc: dict[str, list] = {k: [] for k in keys}
    names: list[str] = []
    t_start = time.perf_counter()
    for seed in range(args.seeds[0], args.seeds[1]):
        if time.perf_counter() - t_start > args.max_s:
            print("time limit reached", flush=True)
            break
        try:
            prob = sample_problem(seed)
        except InvalidProblem:
            continue
        t0 = time.perf_counter()
        sq = Sequencer(prob)
        table = GraspTable(sq, sq.config.max_grasp_width)
        cands = candidate_poses(prob.obj, prob.start_pose, prob.goal_pose, prob.table.height)
        poses = [prob.start_pose, prob.goal_pose]
        rng = np.random.default_rng(seed)
        extra = rng.permutation(len(cands) - 1)[: args.cands]
        poses += [cands[i] for i in extra]
        name = prob.obj.name if hasattr(prob.obj, "name") else str(seed)
        if name not in names:
            names.append(name)
        n = 0
        f = table.filter
        clear = rp.HandClearance(f.obj, f.grasps.tcp, f.padding, FINGER_MAX)
        for pi, pose in enumerate(poses):
            mask = table.mask(("p", pi), pose)
            q = table._masks[("p", pi)][1]
            idx = np.flatnonzero(mask)
            idx = idx[np.argsort(-q[idx], kind="stable")][: args.top]
            if idx.size == 0:
                continue
            ti = time.perf_counter()
            direct = f.reachable(pose, idx, restarts=False)
            full = f.reachable(pose, idx, restarts=True)
            lab = np.where(direct, 2, np.where(full, 1, 0))
            acc["tcp"].append(f.world(pose)[idx])
            acc["label"].append(lab)
            acc["order"].append(np.arange(idx.size))
            acc["seed"].append(np.full(idx.size, seed))
            acc["pose"].append(np.full(idx.size, pi))
            acc["obj"].append(np.full(idx.size, names.index(name)))
            acc["clear"].append(clear(idx))
            top = float(prob.table.height)
            acc["wrist"].append(rp.wrist_margin(f.world(pose)[idx], top, f._clutter))
            acc["t"].append(np.full(idx.size, (time.perf_counter() - ti) / idx.size))
            n += idx.size
        print(f"seed {seed} {name}: {n} grasps, {time.perf_counter() - t0:.1f} s", flush=True)
        np.savez(
            out,
            names=np.asarray(names),
            **{k: np.concatenate(v) if v else np.zeros(0) for k, v in acc.items()},
        )
    return 0


# ------------------------------------------------------------------------------ metrics


def auc(score: np.ndarray, y: np.ndarray) -> float:
    """ROC AUC of ``score`` for ``y`` (ties count half)."""
    y = np.asarray(y, bool)
    pos, neg = score[y], score[~y]
    if not len(pos) or not len(neg):
        return float("nan")
    order = np.argsort(np.concatenate([pos, neg]), kind="stable")
    allv = np.concatenate([pos, neg])[order]
    ranks = np.empty(len(allv))
    _, inv, cnt = np.unique(allv, return_inverse=True, return_counts=True)
    cum = np.cumsum(cnt) - (cnt - 1) / 2.0
    ranks = cum[inv]
    r_pos = np.zeros(len(allv))
    r_pos[order] = ranks
    return float((r_pos[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def replay(groups, key, k: int) -> tuple[int, int, int]:
    """IK solves of a selection of ``k`` per list (one pose), grasps tried in quality order
    (``key`` None) or predicted-reachable first (``key`` (N,) bool, quality order within):
    returns (grasps solved, of them failing, lists where k were found)."""
    solved = failed = found = 0
    for rows, y in groups:
        order = np.arange(len(rows)) if key is None else np.argsort(~key[rows], kind="stable")
        got = 0
        for j in order:
            solved += 1
            if y[j]:
                got += 1
                if got >= k:
                    break
            else:
                failed += 1
        found += got >= k
    return solved, failed, found


def fit_logistic(x: np.ndarray, y: np.ndarray, l2: float = 1e-3, iters: int = 300) -> dict:
    """Logistic regression by Newton's method on standardised features (class-balanced)."""
    mean, std = x.mean(axis=0), x.std(axis=0) + 1e-9
    z = np.column_stack([(x - mean) / std, np.ones(len(x))])
    yy = np.asarray(y, float)
    sw = np.where(yy > 0, 0.5 / max(yy.mean(), 1e-9), 0.5 / max(1 - yy.mean(), 1e-9))
    beta = np.zeros(z.shape[1])
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-np.clip(z @ beta, -30, 30)))
        g = z.T @ (sw * (p - yy)) / len(yy) + l2 * np.r_[beta[:-1], 0.0]
        h = (z * (sw * p * (1 - p))[:, None]).T @ z / len(yy) + l2 * np.eye(len(beta))
        step = np.linalg.solve(h, g)
        beta -= step
        if np.abs(step).max() < 1e-8:
            break
    return {"mean": mean, "std": std, "coef": beta[:-1], "bias": np.array(beta[-1])}


def save(path, w: dict, meta: str) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, meta=np.asarray(meta), **w)


def fit(args) -> int:
    d = np.load(args.labels)
    tcp, lab = d["tcp"], d["label"]
    y = lab > 0
    obj = d["obj"]
    test = obj % 4 == 3
    if args.test_seed_from is not None:
        test = test | (d["seed"] >= args.test_seed_from)
    tr = ~test
    clear = d["clear"].astype(bool)
    wrist = d["wrist"]
    x = rp.learned_features(tcp, clear, wrist)
    w = fit_logistic(x[tr], y[tr], l2=args.l2)
    lr = rp.logistic(x, w)
    reach = rp.geometric_score(tcp)
    geo = rp.predict("geometric", tcp, clear, wrist)
    print(
        f"labels {len(y)}: train {tr.sum()} ({y[tr].mean():.3f} reachable), test {test.sum()} "
        f"({y[test].mean():.3f} reachable); objects {len(d['names'])}, "
        f"{len(np.unique(d['seed']))} problems"
    )
    const = float(y[tr].mean() >= 0.5)
    preds = {
        "constant": (np.zeros(len(y)), np.full(len(y), bool(const))),
        "reach only": (reach, reach > 0),
        "clearance only": (clear.astype(float), clear),
        "wrist only": (wrist, wrist > 0),
        "geometric": (
            geo + 0.01 * (clear + np.clip(reach, -0.5, 0.5) + np.clip(wrist, -1, 1)),
            geo,
        ),
        "logistic": (lr, lr >= 0.5),
    }
    print("| predictor | AUC | accuracy | predicted reachable |")
    print("|---|---|---|---|")
    for nm, (score, pred) in preds.items():
        print(
            f"| {nm} | {auc(score[test], y[test]):.3f} | {np.mean(pred[test] == y[test]):.3f} | "
            f"{pred[test].mean():.3f} |"
        )
    # ordering replay per (seed, pose) list of the test split
    keys = d["seed"] * 100 + d["pose"]
    groups = []
    for g in np.unique(keys[test]):
        rows = np.flatnonzero(keys == g)
        rows = rows[np.argsort(d["order"][rows])]
        groups.append((rows, y[rows]))
    print(f"replay on {len(groups)} held-out grasp lists (one pose each, walked until k pass):")
    print("| k | order | IK solves | of them failing | lists with k found |")
    print("|---|---|---|---|---|")
    for k in (1, 4, 8):
        base = replay(groups, None, k)
        print(f"| {k} | quality | {base[0]} | {base[1]} | {base[2]} |")
        for nm in ("reach only", "clearance only", "wrist only", "geometric", "logistic"):
            r = replay(groups, preds[nm][1], k)
            print(
                f"| {k} | {nm} first | {r[0]} ({r[0] / max(base[0], 1):.2f}x) | "
                f"{r[1]} ({r[1] / max(base[1], 1):.2f}x) | {r[2]} |"
            )
    if args.out:
        save(args.out, w, meta=f"labels={len(y)} train={int(tr.sum())} l2={args.l2}")
        print(f"wrote {args.out}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    la = sub.add_parser("label")
    la.add_argument("--seeds", type=int, nargs=2, default=(90000, 90060))
    la.add_argument("--out", required=True)
    la.add_argument("--top", type=int, default=48)
    la.add_argument("--cands", type=int, default=3)
    la.add_argument("--max-s", type=float, default=900.0)
    fi = sub.add_parser("fit")
    fi.add_argument("labels")
    fi.add_argument("--out", default=None)
    fi.add_argument("--l2", type=float, default=1e-3)
    fi.add_argument("--test-seed-from", type=int, default=None)
    args = ap.parse_args(argv)
    return label(args) if args.cmd == "label" else fit(args)


if __name__ == "__main__":
    raise SystemExit(main())
