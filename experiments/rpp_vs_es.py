"""How good the RPP's ranking is, measured against the Exhaustive Solver (ES).

    # 1. reference: ES on held-out problems (slow; cached per problem, resumable; run with nohup)
    python experiments/rpp_vs_es.py es --seeds 900000:900030 --budget 90 --out out/es_reference
    # 2. the RPP of an exported model against it
    python experiments/rpp_vs_es.py eval runs/NAME/model --ref out/es_reference --csv out/rpp_vs_es.csv
    # 3. time of the RPP's numpy forward per problem (31 candidates)
    python experiments/rpp_vs_es.py speed runs/NAME/model

Held-out problems are ``learn.episodes.pool_problem(seed, split)`` at seeds the training pool
never uses (the pool uses ``cfg.seed * 1_000_003 + i``). ES (``search.solvers.solve_es``) records
the best real cost of every candidate pose (``stats.candidate_costs``; None = no feasible
sequence found) and whether all its grasp pairs were tried in the budget (``candidate_done``).

Per problem ES solved, with the RPP's order of the same candidates by Q-value:

* ``first_feasible``: the RPP's first choice is a pose ES found feasible;
* ``rank_best``: 1-based rank of ES's cheapest pose in the RPP's order (``top3``: rank <= 3);
* ``cost_ratio``: ES's real cost at the RPP's first ES-feasible choice over ES's best cost.

Baselines on the same problems: a uniformly random order (expected values), ES's own order
(the direct goal placement first, then the candidates as generated), and ``pce_exhaustive``: the
candidates sorted by the stage II pseudo reward of the model's PCE over all grasp pairs (what the
RPP was trained to predict, at the price of the grasp filtering and a PCE call per pair).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np


def _seeds(spec: str) -> list[int]:
    if ":" in spec:
        a, b = spec.split(":")
        return list(range(int(a), int(b)))
    return [int(s) for s in spec.split(",")]


def run_es(args) -> None:
    from mjx_reorient.learn.episodes import pool_problem
    from mjx_reorient.search.solvers import SolverConfig, solve_es

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = SolverConfig(budget=args.budget, max_grasps=args.max_grasps, m=args.m, n=args.n)
    for seed in _seeds(args.seeds):
        path = out / f"{args.split}_{seed}.json"
        if path.exists():
            continue
        prob = pool_problem(seed, args.split)
        t0 = time.perf_counter()
        plan = solve_es(prob, cfg)
        rec = {
            "seed": seed,
            "split": args.split,
            "object": prob.object_source,
            "status": plan.status,
            "cost": plan.cost,
            "time_s": time.perf_counter() - t0,
            "config": {
                "budget": cfg.budget,
                "max_grasps": cfg.max_grasps,
                "m": cfg.m,
                "n": cfg.n,
                "seed": cfg.seed,
            },
            "candidate_costs": plan.stats.get("candidate_costs"),
            "candidate_done": plan.stats.get("candidate_done"),
            "n_sequences": plan.stats.get("n_sequences"),
        }
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(rec, indent=1))
        tmp.replace(path)
        print(seed, plan.status, plan.cost, f"{rec['time_s']:.1f}s", flush=True)


def _metrics(order: np.ndarray, costs: list) -> dict:
    feas = np.array([c is not None for c in costs])
    c = np.array([np.inf if v is None else v for v in costs])
    best = int(np.argmin(c))
    rank = int(np.flatnonzero(order == best)[0]) + 1
    first_ok = next(int(k) for k in order if feas[k])
    return {
        "first_feasible": bool(feas[order[0]]),
        "rank_best": rank,
        "top3": rank <= 3,
        "cost_ratio": float(c[first_ok] / c[best]),
    }


def _random_baseline(costs: list) -> dict:
    feas = np.array([c is not None for c in costs])
    k, f = len(costs), feas.sum()
    c = np.array([np.inf if v is None else v for v in costs])
    # the first feasible pose of a random order is uniform over the feasible ones
    return {
        "first_feasible": f / k,
        "rank_best": (k + 1) / 2,
        "top3": min(3, k) / k,
        "cost_ratio": float(np.mean(c[feas]) / c.min()),
    }


def _pce_order(model, rec: dict, k: int) -> np.ndarray:
    """Candidates by the PCE's own pseudo reward (what stage II taught the RPP), best first."""
    from mjx_reorient.learn.episodes import build_entry, pseudo_reward, segment_inputs

    c = rec["config"]
    e = build_entry(rec["seed"], rec["split"], c["m"], c["n"], c["max_grasps"], cand_seed=c["seed"])
    if not len(e.pair_cand):
        return np.array([k - 1] + list(range(k - 1)))
    m = model.pce(segment_inputs(e, model.encoding))
    thr = float(model.meta["networks"]["pce"].get("feasible_threshold", 15.0))
    r = pseudo_reward(e, m, thr)
    r = np.concatenate([r[: k - 1], r[-1:]])  # drop the padding rows
    return np.argsort(-np.nan_to_num(r, nan=-np.inf), kind="stable")


def run_eval(args) -> None:
    from mjx_reorient.learn.episodes import pool_problem
    from mjx_reorient.learn.infer import load_model
    from mjx_reorient.world.placements import candidate_poses

    model = load_model(args.model)
    rows = []
    times = []
    for path in sorted(Path(args.ref).glob("*.json")):
        rec = json.loads(path.read_text())
        if rec["status"] != "solved":
            continue
        prob = pool_problem(rec["seed"], rec["split"])
        c = rec["config"]
        cands = candidate_poses(
            prob.obj, prob.start_pose, prob.goal_pose, prob.table.height, c["m"], c["n"], c["seed"]
        )
        t0 = time.perf_counter()
        q = model.rpp_q(prob, cands)
        times.append(time.perf_counter() - t0)
        costs = rec["candidate_costs"]
        rpp = _metrics(np.argsort(-q, kind="stable"), costs)
        k = len(costs)
        es_order = np.array([k - 1] + list(range(k - 1)))
        es = _metrics(es_order, costs)
        rnd = _random_baseline(costs)
        pce = _metrics(_pce_order(model, rec, k), costs)
        row = {"seed": rec["seed"], "object": rec["object"].get("library", ""), "k": k}
        row["n_feasible"] = sum(v is not None for v in costs)
        row["all_done"] = all(rec["candidate_done"])
        for name, m in (("rpp", rpp), ("pce_exhaustive", pce), ("goal_first", es), ("random", rnd)):
            row.update({f"{name}_{key}": v for key, v in m.items()})
        rows.append(row)
    if not rows:
        raise SystemExit(f"no solved ES problems under {args.ref}")
    out = Path(args.csv)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    summary = {"n_problems": len(rows), "ms_per_problem_median": 1e3 * float(np.median(times))}
    for name in ("rpp", "pce_exhaustive", "goal_first", "random"):
        summary[name] = {
            "first_feasible": float(np.mean([r[f"{name}_first_feasible"] for r in rows])),
            "top3": float(np.mean([r[f"{name}_top3"] for r in rows])),
            "rank_best_median": float(np.median([r[f"{name}_rank_best"] for r in rows])),
            "cost_ratio_median": float(np.median([r[f"{name}_cost_ratio"] for r in rows])),
        }
    text = json.dumps(summary, indent=1)
    out.with_suffix(".json").write_text(text)
    print(text)


def run_speed(args) -> None:
    """Median wall and CPU time of ``model.rpp_q`` (clouds + numpy network) on problems with a
    full candidate set (m * n + 1 poses)."""
    import resource

    from mjx_reorient.learn.episodes import pool_problem
    from mjx_reorient.learn.features import group_indices, problem_clouds
    from mjx_reorient.learn.infer import load_model
    from mjx_reorient.world.placements import candidate_poses

    def cpu():
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    model = load_model(args.model)
    res = {"total": [], "clouds": [], "network": []}
    cpu_total = []
    seed, n_probs = 900000, 0
    while n_probs < args.n_problems:
        prob = pool_problem(seed)
        seed += 1
        cands = candidate_poses(prob.obj, prob.start_pose, prob.goal_pose, 0.0, 5, 6, 0)
        if len(cands) != 31:
            continue
        n_probs += 1
        model.rpp_q(prob, cands)  # warm-up (the first call also loads the numpy network)
        fwd = model._rpp
        for _ in range(args.repeats):
            t0, c0 = time.perf_counter(), cpu()
            model.rpp_q(prob, cands)
            res["total"].append(time.perf_counter() - t0)
            cpu_total.append(cpu() - c0)
            t0 = time.perf_counter()
            pc = problem_clouds(prob, cands, fwd.cloud, 0)
            clouds = np.concatenate([pc.init[None], pc.candidates])
            groups = group_indices(clouds, fwd.net["n_groups"], int(fwd.net["k_neighbors"]))
            res["clouds"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            fwd.q_clouds(clouds, groups)
            res["network"].append(time.perf_counter() - t0)
    out = {f"{k}_ms_median": 1e3 * float(np.median(v)) for k, v in res.items()}
    out["total_cpu_ms_median"] = 1e3 * float(np.median(cpu_total))
    out.update(n_problems=n_probs, repeats=args.repeats, n_candidates=31)
    print(json.dumps(out, indent=1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("es", help="ES reference results, one JSON per problem")
    a.add_argument("--seeds", default="900000:900030", help="a:b (range) or a,b,c")
    a.add_argument("--split", default="train", help="library split of the objects")
    a.add_argument("--budget", type=float, default=90.0)
    a.add_argument("--max-grasps", type=int, default=4)
    a.add_argument("--m", type=int, default=5)
    a.add_argument("--n", type=int, default=6)
    a.add_argument("--out", default="out/es_reference")
    b = sub.add_parser("eval", help="the RPP of a model against the ES reference")
    b.add_argument("model")
    b.add_argument("--ref", default="out/es_reference")
    b.add_argument("--csv", default="out/rpp_vs_es.csv")
    c = sub.add_parser("speed", help="ms per problem of the model's RPP (31 candidates)")
    c.add_argument("model")
    c.add_argument("--n-problems", type=int, default=5)
    c.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    {"es": run_es, "eval": run_eval, "speed": run_speed}[args.cmd](args)


if __name__ == "__main__":
    main()
