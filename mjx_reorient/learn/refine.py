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
held-out labels fell from 86.9% to 70.3%).

The RPP goes on from stage II's whole learner (:func:`carry_stage2`, ``refine.carry_over``): its
AdamW moments, target network, update count and replay buffer of pseudo-reward transitions, at
``rpp_lr``. Each batch draws ``real_fraction`` of its rows from this stage's real transitions and
the rest from the whole buffer; a real reward of a (problem, candidate) replaces the pseudo reward
of that pair in the carried transitions (``relabel``).

The stage is kept only if it improves the held-out figures (:class:`HeldOut`,
:func:`stage3_gate`, applied by :func:`mjx_reorient.learn.train.train`): the greedy choice of the
stage's (PCE, RPP) and of stage II's planned (and executed) for real on problems of held-out
objects and seeds.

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

__all__ = [
    "Outcome",
    "real_outcome",
    "refine",
    "carry_stage2",
    "batch_rows",
    "store_real",
    "HeldOut",
    "stage3_gate",
]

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
    plan = Plan.solved(prob, res, solver="rpp-refine")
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


def carry_stage2(learner: Learner, run, n_problems: int) -> dict:
    """Load stage II's latest learner checkpoint of ``run`` into ``learner`` (its weights stay
    the ones ``learner`` was made with). Returns what was carried (``{"carried": bool, ...}``)."""
    from mjx_reorient.errors import MissingCheckpoint
    from mjx_reorient.learn.dqn import STAGE as RPP_STAGE

    ck = run.checkpointer
    if ck.latest_step(RPP_STAGE) is None:
        return {"carried": False, "why": "no stage II checkpoint in this run"}
    params = learner.params
    try:
        state, step, _, extra = ck.restore(RPP_STAGE, learner.checkpoint_state(jax.random.key(0)))
    except MissingCheckpoint as e:  # another network or replay size
        return {"carried": False, "why": str(e)}
    if extra.get("n_problems", n_problems) != n_problems:
        return {
            "carried": False,
            "why": f"stage II's pool had {extra['n_problems']} problems, this one {n_problems}",
        }
    learner.load_state(dict(state))
    learner.state["params"] = params
    return {
        "carried": True,
        "step": int(step),
        "transitions": int(min(learner.state["n_stored"], len(learner.state["replay_e"]))),
        "updates": int(learner.state["n_updates"]),
    }


def batch_rows(
    rng: np.random.Generator, n: int, is_real: np.ndarray, batch: int, real_fraction: float
) -> np.ndarray:
    """(batch,) buffer rows: ``round(real_fraction * batch)`` drawn from the real rows among the
    first ``n`` (when there are real and carried ones), the rest uniformly from all ``n``."""
    real = np.flatnonzero(is_real[:n])
    if not len(real) or len(real) == n:
        return rng.integers(n, size=batch)
    k = int(round(real_fraction * batch))
    return np.concatenate([real[rng.integers(len(real), size=k)], rng.integers(n, size=batch - k)])


def store_real(learner: Learner, is_real: np.ndarray, e: int, a: int, r: float, relabel: bool):
    """Store a real transition, marking its row in ``is_real``; with ``relabel`` the carried
    (pseudo-reward) transitions of the same (problem, candidate) take its reward."""
    st = learner.state
    n_old = min(int(st["n_stored"]), len(is_real))
    if relabel:  # the outcome supersedes the PCE's estimate of the same decision
        same = (st["replay_e"][:n_old] == e) & (st["replay_a"][:n_old] == a) & ~is_real[:n_old]
        st["replay_r"][:n_old][same] = r
    is_real[int(st["n_stored"]) % len(is_real)] = True
    learner.store(e, a, r)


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
    carried = {"carried": False, "why": "refine.carry_over is off or no stage II weights"}
    if rc.carry_over and rpp_params is not None:
        carried = carry_stage2(learner, run, len(pool))
    is_real = np.zeros(len(learner.state["replay_e"]), bool)
    cap = max(rc.episodes, 1) * rc.n_pairs * 4
    width = len(segment_inputs(pool[0], pce.encoding)[0]) if pce is not None else 1
    buf = {"seg_x": np.zeros((cap, width), np.float32), "seg_m": np.zeros(cap, np.float32)}
    n_seg = 0
    start = 0
    ck = run.checkpointer

    def ck_state():
        s = {
            "learner": learner.checkpoint_state(key),
            **buf,
            "n_seg": np.asarray(n_seg),
            "is_real": is_real,
        }
        if pce is not None:
            s["pce"] = pce.to_tree()
        return s

    if ck.latest_step(STAGE) is not None:
        state, start, _, extra = ck.restore(STAGE, ck_state())
        key = learner.load_state(dict(state["learner"]))
        buf = {k: np.asarray(state[k]) for k in ("seg_x", "seg_m")}
        n_seg = int(state["n_seg"])
        is_real = np.asarray(state["is_real"]).copy()
        carried = extra.get("carried", carried)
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
        store_real(learner, is_real, e, a, r, rc.relabel)
        if pce is not None and out.seg_rows:
            x = segment_inputs(entry, pce.encoding)[out.seg_rows]
            take = min(len(x), cap - n_seg)
            buf["seg_x"][n_seg : n_seg + take] = x[:take]
            buf["seg_m"][n_seg : n_seg + take] = out.seg_cost[:take]
            n_seg += take
        losses = []
        n_buf = min(int(learner.state["n_stored"]), len(is_real))
        for _ in range(rc.updates_per_episode):
            rows = batch_rows(rng, n_buf, is_real, d.batch, rc.real_fraction)
            loss, _ = learner.train_step(arrays, d.batch, rng, d.target_update, rows)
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
        out_of_time = rc.max_wall_s > 0 and log.wall() >= rc.max_wall_s
        if (ep + 1) % rc.ckpt_every == 0 or ep + 1 == rc.episodes or out_of_time:
            ck.save(
                STAGE,
                ep + 1,
                ck_state(),
                rpp.network_config(cfg.rpp),
                {"n_seg": n_seg, "carried": carried},
            )
            run.check_stop(done_here)
        if out_of_time:
            break
    log.close()
    run.plot(STAGE)
    run.refine_carried = carried  # what train() records beside the stage's figures
    return pce, learner.params


class HeldOut:
    """Held-out problems on which a (PCE, RPP) pair is scored with real outcomes.

    On each problem the RPP's greedy choice is planned for real (its grasp pairs in the PCE's
    order, the first ``n_pairs``; executed in physics when ``execute``), exactly as a stage III
    episode does, and scored with the episode reward. Outcomes are memoised per (problem,
    candidate, pairs tried), so scoring stage II and stage III costs real planning only where
    their choices differ.

    Args:
        cfg: the run's config (``cfg.refine`` for the planner, ``cfg.dqn`` for the reward).
        entries: the held-out pool entries (default :meth:`of_config`'s).
        outcome: ``outcome(i, k, pairs) -> (success, cost)`` instead of real planning (tests).
    """

    def __init__(self, cfg: TrainConfig, entries: list[Entry], outcome=None):
        self.cfg, self.entries = cfg, entries
        self.arrays = PoolArrays.of(entries)
        self._outcome = outcome
        self._memo: dict = {}
        self._seqs: dict[int, Sequencer] = {}
        net = cfg.rpp
        self._q = jax.jit(lambda p, c, g: rpp.q_values(net, p, c, g))

    @classmethod
    def of_config(cls, cfg: TrainConfig) -> HeldOut:
        """Problems ``heldout_seed_base + i`` of the ``heldout_split`` objects (with a grasp pair)."""
        rc = cfg.refine
        entries = load_pool(
            cfg, seed_base=rc.heldout_seed_base, n=rc.heldout_problems, split=rc.heldout_split
        )
        return cls(cfg, entries)

    def choices(self, rpp_params) -> np.ndarray:
        """(N,) the greedy candidate of every problem."""
        out = []
        for i in range(len(self.entries)):
            q = np.asarray(
                self._q(
                    rpp_params,
                    self.arrays.clouds[i],
                    tuple(g[i] for g in self.arrays.groups),
                )
            )
            out.append(int(np.argmax(np.where(self.arrays.valid[i], q, -np.inf))))
        return np.asarray(out)

    def _real(self, i: int, k: int, pairs: tuple) -> tuple[bool, float | None]:
        if self._outcome is not None:
            return self._outcome(i, k, pairs)
        entry, rc = self.entries[i], self.cfg.refine
        if i not in self._seqs:
            self._seqs[i] = _sequencer(
                pool_problem(entry.seed, entry.split), rc.planner_budget_s, self.cfg.seed
            )
        out = real_outcome(entry, k, self._seqs[i], np.asarray(pairs, int), rc.n_pairs, rc.execute)
        return out.success, out.cost

    def metrics(self, pce, rpp_params) -> dict:
        """Mean reward, success %, share choosing the goal (the direct sequence) of the greedy
        choices; ``choices`` and ``rewards`` per problem."""
        d, rc = self.cfg.dqn, self.cfg.refine
        t0 = time.perf_counter()
        ks, rs, ok = self.choices(rpp_params), [], []
        for i, (entry, k) in enumerate(zip(self.entries, ks, strict=True)):
            order = _pair_order(entry, pce)
            pairs = tuple(int(q) for q in order if entry.pair_cand[q] == k)[: rc.n_pairs]
            key = (i, int(k), pairs)
            if key not in self._memo:
                self._memo[key] = self._real(i, int(k), pairs)
            success, cost = self._memo[key]
            ok.append(bool(success))
            rs.append(float(reward(success, cost or 0.0, d.fail_cost, d.cost_div)))
        n = len(self.entries)
        goal = [int(k) == e.goal_row for e, k in zip(self.entries, ks, strict=True)]
        return {
            "n": n,
            "reward": float(np.mean(rs)) if n else float("nan"),
            "success": 100.0 * float(np.mean(ok)) if n else float("nan"),
            "goal_chosen": 100.0 * float(np.mean(goal)) if n else float("nan"),
            "choices": [int(k) for k in ks],
            "rewards": rs,
            "seeds": [int(e.seed) for e in self.entries],
            "split": self.entries[0].split if n else None,
            "wall_s": time.perf_counter() - t0,
        }


def stage3_gate(before: dict, after: dict) -> dict:
    """Keep stage III only if it improved the held-out figures of stage II's (PCE, RPP): a higher
    mean reward and no lower success rate on the same problems. Returns ``{"keep", "why"}``."""
    if before.get("seeds") != after.get("seeds"):
        raise ValueError("stage3_gate: before and after were scored on different problems")
    if not before.get("n"):
        return {"keep": False, "why": "no held-out problems to show an improvement on"}
    dr = after["reward"] - before["reward"]
    ds = after["success"] - before["success"]
    keep = dr > 1e-9 and ds >= 0.0
    why = (
        f"held-out mean reward {before['reward']:.3f} -> {after['reward']:.3f} ({dr:+.3f}), "
        f"success {before['success']:.1f}% -> {after['success']:.1f}% ({ds:+.1f} points)"
    )
    return {
        "keep": bool(keep),
        "why": ("improved: " if keep else "not improved: ") + why,
        "rule": "kept only if the held-out mean reward rises and the success rate does not fall",
    }
