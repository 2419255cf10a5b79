"""Stage III: refinement of the RPP and the PCE with real planning and physics execution.

Episodes as in stage II, but the reward of the chosen candidate comes from the simulator: its
grasp pairs, cheapest by the current PCE first, are planned for real by the
:class:`~mjx_reorient.motion.sequence.Sequencer` (IK, OMPL transits, straight pieces; at most
``n_pairs`` of them), the first feasible sequence is executed in MuJoCo physics
(:func:`~mjx_reorient.motion.execution.execute_plan`), and the reward is
``learn.episodes.reward(success, real plan cost)``. Every segment planned on the way is stored with
its real cost ``m``, and every ``pce_finetune_every`` episodes the PCE takes
``pce_finetune_steps`` gradient steps of its own loss on all of them, mixed with
``pce_rehearsal`` times as many stage I labels (:func:`~mjx_reorient.learn.pce.finetune_pce`):
the paper's fix for the gap between predicted and real costs, without forgetting the labels'
scenes (fine-tuned on a few dozen real segments alone, the PCE's feasibility prediction on the
held-out labels fell from 86.9% to 70.3%). The RPP keeps the stage II learner (replay, AdamW, target network) at
``rpp_lr``.

Without a PCE (``pce=None``: the Fig. 3 ablation "real rewards from the start") the grasp pairs are
tried in grasp-quality order and nothing is fine-tuned.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from mjx_reorient.geometry import pose_to_matrix
from mjx_reorient.learn import rpp
from mjx_reorient.learn.config import TrainConfig
from mjx_reorient.learn.dqn import Learner, PoolArrays, load_pool
from mjx_reorient.learn.episodes import Entry, pool_problem, reward, segment_inputs
from mjx_reorient.motion.costs import FAIL_COST
from mjx_reorient.motion.execution import execute_plan
from mjx_reorient.motion.plan import Plan
from mjx_reorient.motion.planning import PlannerConfig
from mjx_reorient.motion.sequence import SequenceConfig, Sequencer

__all__ = ["Outcome", "real_outcome", "refine"]

STAGE = "refine"


class Outcome:
    """Result of planning and executing one candidate for real.

    Attributes:
        success: a sequence was planned and (if executed) reached the goal in physics.
        cost: the plan metric ``10 * sum(m)`` of that sequence (None without one).
        planned: a sequence was found by planning (before execution).
        seg_rows: (S,) rows of the entry's segments that were planned.
        seg_cost: (S,) their real costs ``m`` (20 = failure).
        plan_s, exec_s: wall time in [s] of planning and of execution.
    """

    def __init__(self):
        self.success = False
        self.planned = False
        self.cost = None
        self.seg_rows: list[int] = []
        self.seg_cost: list[float] = []
        self.plan_s = 0.0
        self.exec_s = 0.0


def _sequencer(problem, planner_budget_s: float, seed: int) -> Sequencer:
    cfg = SequenceConfig(planner=PlannerConfig(time_limit=planner_budget_s, seed=seed))
    return Sequencer(problem, cfg)


def real_outcome(
    entry: Entry,
    k: int,
    sq: Sequencer,
    pair_order: np.ndarray,
    n_pairs: int,
    execute: bool,
) -> Outcome:
    """Plan (and execute) candidate ``k`` of ``entry`` for real.

    Args:
        entry: the problem's pool entry.
        k: candidate row.
        sq: the problem's sequencer (segment cache shared across episodes).
        pair_order: (Q,) pair indices, preferred first; the first ``n_pairs`` of candidate ``k``
            are planned.
        n_pairs: sequences to try at most.
        execute: run the first feasible plan in physics.
    """
    out = Outcome()
    prob = sq.problem
    pairs = [q for q in pair_order if entry.pair_cand[q] == k][:n_pairs]
    t0 = time.perf_counter()
    t_start, t_k = pose_to_matrix(prob.start_pose), pose_to_matrix(entry.candidates[k])
    goal = k == entry.goal_row
    seen = set()
    res = None
    for q in pairs:
        g0, gi = int(entry.pair_g0[q]), int(entry.pair_gi[q])
        w0 = float(entry.grasp_width[g0])
        t_g0 = t_start @ entry.grasp_tcp[g0]
        if goal:
            r = sq.sequence(None, k, g0, t_g0, w0)
        else:
            t_gi = t_k @ entry.grasp_tcp[gi]
            r = sq.sequence(
                entry.candidates[k], k, g0, t_g0, w0, gi, t_gi, float(entry.grasp_width[gi])
            )
        for j, row in enumerate(entry.pair_segs[q]):
            if row < 0 or row in seen:
                continue
            seen.add(int(row))
            out.seg_rows.append(int(row))
            out.seg_cost.append(float(r.segment_costs[j]))
            if r.segment_costs[j] >= FAIL_COST:  # later segments were not planned
                break
        if r.success:
            res = r
            break
    out.plan_s = time.perf_counter() - t0
    if res is None:
        return out
    out.planned, out.cost = True, float(res.cost)
    if not execute:
        out.success = True
        return out
    plan = Plan(
        status="solved",
        start_pose=prob.start_pose,
        goal_pose=prob.goal_pose,
        steps=tuple(res.steps),
        reorientation_poses=res.reorientation_poses,
        cost=res.cost,
        solver="rpp-refine",
    )
    t1 = time.perf_counter()
    out.success = bool(execute_plan(plan, prob).success)
    out.exec_s = time.perf_counter() - t1
    return out


def _pair_order(entry: Entry, pce) -> np.ndarray:
    """Pairs by predicted sequence cost (PCE), or by grasp quality (their build order) without."""
    if pce is None or not len(entry.pair_cand):
        return np.arange(len(entry.pair_cand))
    m = np.append(np.asarray(pce(segment_inputs(entry, pce.encoding))), 0.0)
    return np.argsort(m[entry.pair_segs].sum(1), kind="stable")


def refine(cfg: TrainConfig, pce, rpp_params, run, pool: list[Entry] | None = None):
    """Stage III. Returns ``(pce, rpp_params)``, both refined.

    Args:
        cfg: the run's config (``cfg.refine``, and ``cfg.dqn`` for the learner and the reward).
        pce: the :class:`~mjx_reorient.learn.pce.PCEParams` to fine-tune, or None (ablation: no
            PCE, grasp pairs in quality order).
        rpp_params: stage II's RPP parameters, or None to start from fresh weights.
        run: the :class:`~mjx_reorient.learn.run.RunContext`.
        pool: the episode pool (default :func:`~mjx_reorient.learn.dqn.load_pool`).
    """
    from mjx_reorient.learn.pce import finetune_pce
    from mjx_reorient.learn.pce_eval import load_pce_data

    rehearsal = None  # stage I labels, loaded at the first fine-tuning round

    rc, d = cfg.refine, cfg.dqn
    pool = load_pool(cfg) if pool is None else pool
    arrays = PoolArrays.of(pool)
    key = jax.random.key(cfg.seed + 3)
    key, k_init = jax.random.split(key)
    learner = Learner(
        cfg.rpp,
        rc.rpp_lr,
        d.weight_decay,
        d.betas,
        d.huber_delta,
        d.gamma,
        d.tau,
        d.replay_size,
        k_init,
        rpp_params,
    )
    cap = max(rc.episodes, 1) * rc.n_pairs * 4
    width = len(segment_inputs(pool[0], pce.encoding)[0]) if pce is not None else 1
    buf = {"seg_x": np.zeros((cap, width), np.float32), "seg_m": np.zeros(cap, np.float32)}
    n_seg = 0
    start = 0
    ck = run.checkpointer

    def ck_state():
        s = {"learner": learner.checkpoint_state(key), **buf, "n_seg": np.asarray(n_seg)}
        if pce is not None:
            s["pce"] = pce.to_tree()
        return s

    if ck.latest_step(STAGE) is not None:
        state, start, _, _ = ck.restore(STAGE, ck_state())
        key = learner.load_state(dict(state["learner"]))
        buf = {k: np.asarray(state[k]) for k in ("seg_x", "seg_m")}
        n_seg = int(state["n_seg"])
        if pce is not None:
            pce = type(pce).from_tree(state["pce"], pce.network())
    log = run.logger(STAGE, resume_step=start)
    seqs: dict[int, Sequencer] = {}
    pce_loss = float("nan")
    done_here = 0
    for ep in run.progress(STAGE, rc.episodes, initial=start):
        rng = np.random.default_rng([cfg.seed, 3, ep])
        e = int(rng.integers(len(pool)))
        entry = pool[e]
        key, k_act = jax.random.split(key)
        a, _ = learner.act(arrays, e, k_act, rc.eps)
        if e not in seqs:
            seqs[e] = _sequencer(
                pool_problem(entry.seed, entry.split), rc.planner_budget_s, cfg.seed
            )
        out = real_outcome(entry, a, seqs[e], _pair_order(entry, pce), rc.n_pairs, rc.execute)
        r = float(reward(out.success, out.cost or 0.0, d.fail_cost, d.cost_div))
        learner.store(e, a, r)
        if pce is not None and out.seg_rows:
            x = segment_inputs(entry, pce.encoding)[out.seg_rows]
            take = min(len(x), cap - n_seg)
            buf["seg_x"][n_seg : n_seg + take] = x[:take]
            buf["seg_m"][n_seg : n_seg + take] = out.seg_cost[:take]
            n_seg += take
        losses = []
        for _ in range(rc.updates_per_episode):
            loss, _ = learner.train_step(arrays, d.batch, rng, d.target_update)
            losses.append(loss)
        if pce is not None and (ep + 1) % rc.pce_finetune_every == 0 and n_seg:
            key, k_ft = jax.random.split(key)
            ft_x, ft_m = buf["seg_x"][:n_seg], buf["seg_m"][:n_seg]
            if rc.pce_rehearsal > 0:
                if rehearsal is None:
                    rehearsal = load_pce_data(cfg.labels_dir, "train", pce.encoding)
                pick = np.random.default_rng([cfg.seed, 4, ep]).integers(
                    len(rehearsal.x), size=int(np.ceil(rc.pce_rehearsal * n_seg))
                )
                ft_x = np.concatenate([ft_x, rehearsal.x[pick]])
                ft_m = np.concatenate([ft_m, rehearsal.cost[pick]])
            pce, pce_loss = finetune_pce(
                pce,
                ft_x,
                ft_m,
                rc.pce_finetune_steps,
                rc.pce_lr,
                k_ft,
                batch=min(64, len(ft_x)),
            )
        done_here += 1
        if (ep + 1) % rc.log_every == 0 or ep + 1 == rc.episodes:
            log.log(
                ep + 1,
                reward=r,
                success=float(out.success),
                planned=float(out.planned),
                cost=out.cost if out.cost is not None else float("nan"),
                goal_chosen=float(a == entry.goal_row),
                loss=float(np.mean(losses)),
                pce_loss=pce_loss,
                plan_s=out.plan_s,
                exec_s=out.exec_s,
            )
        if (ep + 1) % rc.ckpt_every == 0 or ep + 1 == rc.episodes:
            ck.save(STAGE, ep + 1, ck_state(), rpp.network_config(cfg.rpp), {"n_seg": n_seg})
            run.check_stop(done_here)
    log.close()
    run.plot(STAGE)
    return pce, learner.params
