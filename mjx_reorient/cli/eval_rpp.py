"""``mjx-reorient eval-rpp``: the RPP's candidate order beside goal-first, placement order, random
and the oracle, on held-out problems with ES's reference (:mod:`mjx_reorient.search.rpp_eval`).

    mjx-reorient eval-rpp --model models/default --n 200 --ref-cache out/rpp_ref/test

Besides the model's order (``rpp``; ``rpp+prior``: the direct sequence first when its Q-value
predicts success; ``direct, then rpp``: the anytime solver's use, direct always first), the
baselines: ``goal-first``, ``placement`` (the candidate set's own order), ``random``, ``grasp
count`` (the direct sequence first when the start and the goal share a grasp by the hand's table
test, then the candidates by the smaller of their shared-grasp counts with the start and with the
goal, :mod:`mjx_reorient.learn.rpp_feat`'s feature, untrained) and ``oracle`` (ES's best first).

Problems are ``learn.episodes.pool_problem(seed_base + i, split)`` (default: the held-out objects,
seeds from 7,000,000, never used in training); the ES reference of each is read from
``--ref-cache`` or, with ``--compute``, computed and written there (seconds to a minute each).
Problems without a usable grasp at the start or the goal are not scored.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

__all__ = ["register", "cmd_eval_rpp", "evaluate_orders"]

DIRECT_Q = 0.0
"""``rpp+prior``: the direct sequence goes first when its Q-value (a predicted episode reward;
success scores about 3-5, failure -3) is above this; the network ranks the rest."""


def _rpp_forward(model):
    """The model's numpy RPP (loaded on first use, as ``model.rpp_q`` does)."""
    if model._rpp is None:
        from mjx_reorient.learn import rpp_numpy

        sub = {k[4:]: v for k, v in model.weights.items() if k.startswith("rpp/")}
        model._rpp = rpp_numpy.load(model.meta["networks"]["rpp"], sub)
    return model._rpp


def evaluate_orders(
    model, problems, refs, seed: int = 0, log=None, feat_cache=None
) -> tuple[dict, dict]:
    """Orders of every method for each problem; returns ``(metrics by method, timing)``.

    ``problems[i]`` may be None when its features are in ``feat_cache`` (``KEY.feat.npy``, KEY =
    ``refs[i]["key"]``) and the model's RPP is the fast one (``rpp_feat``): it is scored on them.
    """
    import numpy as np

    from mjx_reorient.learn.rpp_feat import FEATURES, KIND, candidate_features
    from mjx_reorient.motion.grasp_table import GraspTable
    from mjx_reorient.motion.sequence import Sequencer
    from mjx_reorient.search.rpp_eval import baseline_orders, oracle_order, order_metrics

    rng = np.random.default_rng(seed)
    orders: dict[str, list] = {}
    q_times = []
    has_rpp = model is not None and getattr(model, "has_rpp", False)
    fast = has_rpp and model.meta["networks"]["rpp"].get("kind") == KIND
    for i, (prob, ref) in enumerate(zip(problems, refs, strict=True)):
        k = int(ref["n_candidates"])
        got = baseline_orders(k, rng)
        got["oracle"] = oracle_order(ref)
        fpath = None if feat_cache is None else Path(feat_cache) / f"{ref['key']}.feat.npy"
        cands = grasps = None
        if prob is not None:
            cands = prob.candidate_poses(5, 6, 0)
        if fpath is not None and fpath.is_file():
            f = np.load(fpath)
        else:
            grasps = GraspTable(Sequencer(prob), 0.07).grasps
            f = candidate_features(prob, cands, grasps)
            if fpath is not None:
                np.save(fpath, f)
        n_min, n_direct = f[:, FEATURES.index("log_n_min")], f[-1, FEATURES.index("log_n_direct")]
        by_n = np.argsort(-n_min[:-1], kind="stable")
        got["grasp count"] = np.array([k - 1, *by_n] if n_direct > 0 else [*by_n, k - 1])
        if has_rpp:
            t = time.perf_counter()
            if fast:  # the same forward, on the features
                q = np.asarray(_rpp_forward(model).q_features(f), float)
            else:
                if grasps is None:
                    grasps = GraspTable(Sequencer(prob), 0.07).grasps
                q = np.asarray(model.rpp_q(prob, cands, grasps=grasps), float)
            q_times.append(time.perf_counter() - t)
            by_q = np.argsort(-q, kind="stable")
            got["rpp"] = by_q
            rest = by_q[by_q != k - 1]
            got["rpp+prior"] = (
                np.array([k - 1, *rest]) if q[k - 1] > DIRECT_Q else np.array([*rest, k - 1])
            )
            got["direct, then rpp"] = np.array([k - 1, *rest])
        for name, o in got.items():
            orders.setdefault(name, []).append(o)
        if log is not None:
            log(i)
    metrics = {name: order_metrics(o, refs) for name, o in orders.items()}
    timing = {"rpp_q_s_median": float(np.median(q_times)) if q_times else None}
    return metrics, timing


def cmd_eval_rpp(args) -> int:
    from mjx_reorient.errors import InvalidConfig, InvalidProblem
    from mjx_reorient.learn.episodes import pool_problem
    from mjx_reorient.search.model import get_model
    from mjx_reorient.search.rpp_eval import RefConfig, cached_reference, problem_key

    if args.n < 1:
        raise InvalidConfig(f"--n must be >= 1, got {args.n}")
    model = get_model(args.model)
    cache = Path(args.ref_cache)
    problems, refs, skipped = [], [], 0
    ref_s = []
    # seed -> problem key, so that a fast RPP is scored without sampling the problems again
    index_path = cache / f"index_{args.split}.json"
    index = json.loads(index_path.read_text()) if index_path.is_file() else {}
    fast = getattr(model, "has_rpp", False) and (
        model.meta["networks"]["rpp"].get("kind") == "rpp_feat"
    )
    for i in range(args.n):
        seed = str(args.seed_base + i)
        key = index.get(seed)
        feats_there = key is not None and (cache / f"{key}.feat.npy").is_file()
        if (
            key is not None
            and (cache / f"{key}.json").is_file()
            and feats_there
            and (fast or not getattr(model, "has_rpp", False))
        ):
            prob = None
            ref = json.loads((cache / f"{key}.json").read_text())
        else:
            try:
                prob = pool_problem(int(seed), args.split)
            except InvalidProblem:
                skipped += 1
                continue
            key = problem_key(prob, RefConfig())
            if not (cache / f"{key}.json").is_file() and not args.compute:
                skipped += 1
                continue
            ref = cached_reference(prob, cache)
            index[seed] = key
        ref["key"] = key
        ref_s.append(float(ref.get("time_s", 0.0)))
        problems.append(prob)
        refs.append(ref)
    if index:
        index_path.write_text(json.dumps(index))
    if not problems:
        raise InvalidConfig(f"no problem has an ES reference in {cache} (run with --compute)")
    metrics, timing = evaluate_orders(model, problems, refs, args.seed, feat_cache=cache)
    some = next(iter(metrics.values()))
    print(
        f"{len(problems)} problems with an ES reference ({skipped} of {args.n} skipped: not "
        f"sampleable or no reference); {some['n']} with a usable grasp at start and goal, "
        f"{some['n_reorient']} need a reorientation (direct infeasible, a candidate feasible)"
    )
    print(
        f"{'method':<18} {'direct right %':>15} {'first feasible %':>17} "
        f"{'1st candidate feasible %':>25} {'ES best in top 3 %':>19}"
    )
    for name, m in metrics.items():
        print(
            f"{name:<18} {m['direct_right']:>15.1f} {m['first_feasible']:>17.1f} "
            f"{m['first_cand_feasible']:>25.1f} {m['best_in_top3']:>19.1f}"
        )
    if timing["rpp_q_s_median"] is not None:
        print(f"RPP forward: {1000 * timing['rpp_q_s_median']:.1f} ms median per problem")
    if args.gate:
        from mjx_reorient.learn.rpp_gate import apply

        if not hasattr(model, "model_dir") or not Path(str(model.model_dir)).is_dir():
            raise InvalidConfig("--gate needs --model DIR (a model folder)")
        g = apply(
            model.model_dir,
            metrics,
            {"n_problems": len(problems), "split": args.split, "seed_base": args.seed_base,
             "n_asked": args.n, "date": time.strftime("%Y-%m-%d", time.gmtime()),
             "rpp_forward_ms_median": None if timing["rpp_q_s_median"] is None
             else 1000 * timing["rpp_q_s_median"]},
        )  # fmt: skip
        verdict = "ships" if g["ship"] else "REJECTED: the solver uses the heuristic order"
        print(f"RPP gate: {verdict} ({g['why']}); written to {model.model_dir}/model.json")
    if args.json:
        out = {
            "n_problems": len(problems),
            "metrics": metrics,
            "timing": timing,
            "ref_time_s_total": sum(ref_s),
            "model": str(getattr(model, "model_dir", args.model)),
            "split": args.split,
            "seed_base": args.seed_base,
        }
        Path(args.json).write_text(json.dumps(out, indent=2))
        print(f"wrote {args.json}")
    return 0


def register(sub) -> None:
    p = sub.add_parser(
        "eval-rpp",
        help="the RPP's candidate order vs goal-first, placement order, random and ES's oracle",
    )
    p.add_argument("--model", default=None, help="model folder (default models/default/)")
    p.add_argument("--n", type=int, default=200, help="problems (seeds seed_base .. + n - 1)")
    p.add_argument("--seed-base", type=int, default=7_000_000, help="first problem seed")
    p.add_argument("--split", default="test", help="library split of the objects (test: held out)")
    p.add_argument("--ref-cache", default="out/rpp_ref/test", help="ES reference cache folder")
    p.add_argument("--compute", action="store_true", help="compute missing references (slow)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random order")
    p.add_argument("--json", default=None, help="also write the figures as JSON here")
    p.add_argument(
        "--gate",
        action="store_true",
        help="write the verdict into the model's model.json (a rejected RPP is switched off)",
    )
    p.set_defaults(func=cmd_eval_rpp)
