"""Labels of solver-domain queries (:mod:`mjx_reorient.batch.queries`): the sequencer's segments.

Each query is planned as :class:`~mjx_reorient.motion.sequence.Sequencer` plans it, piece by
piece, but for a whole chunk of queries at once:

1. *Grasp IK* (``ik_jax.solve``, all targets and ``1 + ik_seeds`` starts in one batched call, the
   first start the home configuration as the sequencer seeds grasps): the grasp to take (free) or
   the held grasp (carry), and for a regrasp the released grasp; the first converged start that
   is collision-free with the object resting at its pose wins.
2. *Straight pieces* (``ik_jax.straight``, all in one call): the retreat after a release, the
   approach to the grasp (solved backwards from the grasp, as the sequencer does), the lift; for a
   carry then the placement IK (seeded at the lift's top), the set-down and the final retreat.
   Every piece is resampled at 0.05 rad and checked densely (``check_path``) in the state the
   sequencer checks it in (object resting; held with table contact tolerated for lift and
   set-down).
3. *Transits* (:class:`~mjx_reorient.batch.batched_planner.BatchedPlanner`): queries sharing a
   checker state (scene and resting pose for free transits; scene and held grasp for carries)
   in one planner call each.
4. *Cost*: ``costs.segment_cost`` of the pieces, the sequencer's own function; ``FAIL_COST`` when
   an IK, straight piece or transit fails (``stage`` tells which).

IK solutions and straight pieces (:mod:`~mjx_reorient.batch.segment_pieces`) are checked by
MuJoCo C (``CollisionChecker``, the sequencer's 4 mm padding) on every backend. The transits are planned on MuJoCo C (backend ``"cpu"``) or on the
GPU sphere kernel (``"gpu"``: one kernel per scene and resting pose, stacked, at the kernel's 2 mm
padding), whose paths MuJoCo C audits on a random sample of ``audit`` paths a run
(``validation.audit_paths``: exact geometry, 0.005 rad; ``counts["audit_invalid"]``).
"""

from __future__ import annotations

import time

import numpy as np

from mjx_reorient.batch.queries import CARRY, FREE_HOME, FREE_REGRASP, Queries, SceneSet
from mjx_reorient.batch.segment_pieces import SegmentPieces
from mjx_reorient.geometry import invert
from mjx_reorient.motion import costs
from mjx_reorient.world import robot

__all__ = ["STAGES", "SegmentLabeller"]

STAGES = (
    "ok",
    "no_grasp",
    "grasp_ik",
    "release_ik",
    "retreat",
    "approach",
    "lift",
    "place_ik",
    "set_down",
    "final_retreat",
    "transit",
)
"""Values of the ``stage`` array: where a query failed (``"ok"``: it did not)."""


def _translate_local(t: np.ndarray, d: float) -> np.ndarray:
    out = t.copy()
    out[:, :3, 3] = t[:, :3, 3] + d * t[:, :3, 2]
    return out


def _translate_world_z(t: np.ndarray, dz: float) -> np.ndarray:
    out = t.copy()
    out[:, 2, 3] += dz
    return out


class SegmentLabeller:
    """Plans chunks of solver-domain queries (see the module docstring).

    Args:
        scenes: the run's scenes.
        seq: the sequencer's settings (approach, lift, retreat, Cartesian step, joint jump).
        planner_config: the transit planner's settings (a ``BatchedPlannerConfig``).
        ik_seeds: random IK starts after the first.
        seed: the run's seed (IK starts, planner keys).
        backend: ``"cpu"`` (transits on MuJoCo C) or ``"gpu"`` (the stacked sphere kernels).
        audit: transit paths of the GPU backend that MuJoCo C audits, a run in all.

    ``pieces`` (:class:`~mjx_reorient.batch.segment_pieces.SegmentPieces`) holds the checkers,
    one per (scene, resting pose), shared with the planner (``checkers``, ``ck_index``).
    """

    def __init__(
        self,
        scenes: SceneSet,
        seq,
        planner_config,
        ik_seeds: int,
        seed: int,
        backend: str = "cpu",
        audit: int = 2000,
    ):
        import jax

        from mjx_reorient.batch.backends import mujoco_check_fn
        from mjx_reorient.batch.batched_planner import BatchedPlanner

        self.scenes = scenes
        self.seq = seq
        self.seed = int(seed)
        self.timing = dict(ik_s=0.0, pieces_s=0.0, plan_s=0.0, compile_s=0.0, audit_s=0.0)
        self.counts = dict(transits=0, audited=0, audit_invalid=0)
        # One MuJoCo C checker per (scene, resting pose): the planner's "scene" of a query.
        self.pieces = SegmentPieces(scenes, seq, ik_seeds, seed, self.timing)
        self.checkers, self.ck_index = self.pieces.checkers, self.pieces.ck_index
        self.backend = backend
        self.audit = int(audit)
        if backend == "cpu":
            cpu = jax.local_devices(backend="cpu")[0]
            check = mujoco_check_fn(self.checkers)
            self.planner = BatchedPlanner(check, planner_config, device=cpu)
        else:
            # The chunks' calls share the largest stage shapes: few compilations per run.
            self.planner = BatchedPlanner(
                self._kernel_check_fn(), planner_config, reuse_shapes=True
            )
        self._audit_rng = np.random.default_rng([self.seed, 10])

    def _kernel_check_fn(self):
        """The GPU backend: one sphere kernel per (scene, resting pose), one padded size,
        stacked (query ``scene_id`` = the checker index of the CPU backend)."""
        from mjx_reorient.batch.backends import kernel_check_fn
        from mjx_reorient.batch.collision_mjx import check_config
        from mjx_reorient.batch.kernel_build import make_sphere_kernels
        from mjx_reorient.batch.kernel_model import set_object_pose, stack_kernels
        from mjx_reorient.world.scene import Scene

        kern = make_sphere_kernels([Scene(sc.problem) for sc in self.scenes.scenes])
        per = [
            set_object_pose(kern[s], pose)
            for s, sc in enumerate(self.scenes.scenes)
            for pose in sc.poses
        ]
        return kernel_check_fn(check_config, stack_kernels(per), robot.FINGER_MAX)

    # ------------------------------------------------------------------ the chunk

    def label(self, q: Queries) -> dict:
        """Labels of the queries ``q``: arrays ``cost``, ``success``, ``stage`` (index into
        :data:`STAGES`), ``path_len`` (waypoints of the whole segment at 0.05 rad), ``q_start``,
        ``q_goal`` (the configurations at the segment's ends; NaN where unknown)."""
        cfg = self.seq
        n = len(q)
        stage = np.zeros(n, np.int8)
        stage[q.kind < 0] = STAGES.index("no_grasp")
        home = np.tile(robot.HOME_Q, (n, 1))
        free = np.flatnonzero((q.kind == FREE_HOME) | (q.kind == FREE_REGRASP))
        regr = np.flatnonzero(q.kind == FREE_REGRASP)
        carry = np.flatnonzero(q.kind == CARRY)
        sid, pa, pb, ga = q.scene_id, q.pose_a, q.pose_b, q.grasp_a
        qid = q.index.astype(np.int64)

        def fail(rows, name):
            rows = rows[stage[rows] == 0]
            stage[rows] = STAGES.index(name)

        # 1. grasp IK, seeded at home, the object resting where it is grasped / released.
        tg_rows = np.concatenate([free, regr, carry])
        targets = np.concatenate([q.goal_tcp[free], q.start_tcp[regr], q.start_tcp[carry]])
        st = [(int(sid[r]), "free", int(pb[r])) for r in np.concatenate([free, regr])]
        st += [(int(sid[r]), "free", int(pa[r])) for r in carry]
        ids = np.concatenate([qid[free] * 4, qid[regr] * 4 + 1, qid[carry] * 4])
        found, qsol = self.pieces.ik(targets, home[tg_rows], ids, st)
        nf, nr = len(free), len(regr)
        q_grasp = np.full((n, 7), np.nan)
        q_rel = np.full((n, 7), np.nan)
        q_grasp[free] = qsol[:nf]
        q_rel[regr] = qsol[nf : nf + nr]
        q_grasp[carry] = qsol[nf + nr :]
        fail(free[~found[:nf]], "grasp_ik")
        fail(regr[~found[nf : nf + nr]], "release_ik")
        fail(carry[~found[nf + nr :]], "grasp_ik")

        # 2. straight pieces from the grasp configurations.
        live = lambda rows: rows[stage[rows] == 0]  # noqa: E731
        r_ret, r_app, r_lift = live(regr), live(free), live(carry)
        qf = np.concatenate([q_rel[r_ret], q_grasp[r_app], q_grasp[r_lift]])
        tt = np.concatenate(
            [
                _translate_local(q.start_tcp[r_ret], -cfg.retreat_distance),
                _translate_local(q.goal_tcp[r_app], -cfg.approach_distance),
                _translate_world_z(q.start_tcp[r_lift], cfg.lift_height),
            ]
        )
        st = [(int(sid[r]), "free", int(pb[r])) for r in np.concatenate([r_ret, r_app])]
        st += [(int(sid[r]), "held_table", int(ga[r]), float(q.width[r])) for r in r_lift]
        got = self.pieces.pieces(qf, tt, st)
        retreat = dict(zip(r_ret, got[: len(r_ret)], strict=True))
        up = dict(zip(r_app, got[len(r_ret) : len(r_ret) + len(r_app)], strict=True))
        lift = dict(zip(r_lift, got[len(r_ret) + len(r_app) :], strict=True))
        fail(np.array([r for r, p in retreat.items() if p is None], int), "retreat")
        fail(np.array([r for r, p in up.items() if p is None], int), "approach")
        fail(np.array([r for r, p in lift.items() if p is None], int), "lift")

        # 3. carries: placement IK from the lift's top, set-down, final retreat.
        rc = live(carry)
        tops = np.array([lift[r][-1] for r in rc]).reshape(-1, 7)
        st = [(int(sid[r]), "held_table", int(ga[r]), float(q.width[r])) for r in rc]
        found, q_place = self.pieces.ik(q.goal_tcp[rc], tops, qid[rc] * 4 + 2, st)
        qp_all = np.full((n, 7), np.nan)
        qp_all[rc] = q_place
        fail(rc[~found], "place_ik")
        rc = live(carry)
        r_fin = rc[q.final_retreat[rc]]
        qf = np.concatenate([qp_all[rc], qp_all[r_fin]])
        tt = np.concatenate(
            [
                _translate_world_z(q.goal_tcp[rc], cfg.lift_height),
                _translate_local(q.goal_tcp[r_fin], -cfg.retreat_distance),
            ]
        )
        st = [(int(sid[r]), "held_table", int(ga[r]), float(q.width[r])) for r in rc]
        st += [(int(sid[r]), "free", int(pb[r])) for r in r_fin]
        got = self.pieces.pieces(qf, tt, st)
        down = dict(zip(rc, got[: len(rc)], strict=True))
        back = dict(zip(r_fin, got[len(rc) :], strict=True))
        fail(np.array([r for r, p in down.items() if p is None], int), "set_down")
        fail(np.array([r for r, p in back.items() if p is None], int), "final_retreat")

        # 4. transits, all in one planner call: the scene of a query is its checker (scene and
        # resting pose); a carry holds the object at its grasp with the grasp's width.
        rf, rc = live(free), live(carry)
        rr = np.concatenate([rf, rc]).astype(int)
        transit: dict = {}
        if len(rr):
            qa = np.array(
                [retreat[r][-1] if q.kind[r] == FREE_REGRASP else robot.HOME_Q for r in rf]
                + [lift[r][-1] for r in rc]
            ).reshape(-1, 7)
            qb = np.array([up[r][-1] for r in rf] + [down[r][-1] for r in rc]).reshape(-1, 7)
            ck = np.array(
                [self.ck_index[(int(sid[r]), int(pb[r]))] for r in rf]
                + [self.ck_index[(int(sid[r]), int(pa[r]))] for r in rc],
                np.int32,
            )
            carrying = np.zeros(len(rr), bool)
            carrying[len(rf) :] = True
            attach = np.tile(np.eye(4), (len(rr), 1, 1))
            finger = np.full(len(rr), robot.FINGER_MAX)
            for j, r in enumerate(rc):
                attach[len(rf) + j] = invert(self.scenes.scenes[int(sid[r])].grasps_obj[ga[r]])
                finger[len(rf) + j] = q.width[r] / 2.0
            t0 = time.perf_counter()
            res = self.planner.plan(
                qa,
                qb,
                seed=self.seed,
                query_ids=qid[rr],
                scene_id=ck,
                attach_T=attach,
                carrying=carrying,
                finger=finger,
            )
            self.timing["plan_s"] += time.perf_counter() - t0
            self.timing["compile_s"] += res.timing.get("compile_s", 0.0)
            for j, r in enumerate(rr):
                transit[r] = res.path(j) if res.success[j] else None
            self.counts["transits"] += len(rr)
            if self.backend != "cpu":
                _audit(self, res, ck, carrying, attach, finger)
        fail(np.array([r for r, p in transit.items() if p is None], int), "transit")

        # 5. the sequencer's cost of the pieces.
        cost = np.full(n, costs.FAIL_COST)
        plen = np.zeros(n, np.int64)
        for r in np.flatnonzero(stage == 0):
            if q.kind[r] == CARRY:
                pieces = [lift[r], transit[r], down[r][::-1]]
                if q.final_retreat[r]:
                    pieces.append(back[r])
            else:
                pieces = ([retreat[r]] if q.kind[r] == FREE_REGRASP else []) + [
                    transit[r],
                    up[r][::-1],
                ]
            cost[r] = costs.segment_cost(pieces)
            plen[r] = costs.path_len(costs.join_pieces(pieces))
        q_start = np.where(q.kind[:, None] == FREE_HOME, home, np.nan)
        q_start[regr] = q_rel[regr]
        q_start[carry] = q_grasp[carry]
        q_goal = np.full((n, 7), np.nan)
        q_goal[free] = q_grasp[free]
        q_goal[carry] = qp_all[carry]
        return {
            "cost": cost,
            "success": stage == 0,
            "stage": stage,
            "path_len": plen,
            "q_start": q_start,
            "q_goal": q_goal,
        }


def _audit(lab: SegmentLabeller, res, ck, carrying, attach, finger) -> None:
    """``validation.audit_paths`` (MuJoCo C, exact geometry) of a random sample of the kernel's
    transit paths, ``lab.audit`` a run in all, spread over its chunks (counts ``audited``,
    ``audit_invalid``)."""
    from mjx_reorient.batch.validation import audit_paths

    left = lab.audit - lab.counts["audited"]
    if left <= 0:
        return
    t0 = time.perf_counter()
    rep = audit_paths(
        res,
        lab.checkers,
        n=left,
        seed=int(lab._audit_rng.integers(2**31)),
        scene_id=ck,
        attach_T=attach,
        carrying=carrying,
        finger=finger,
    )
    lab.counts["audited"] += rep.n_audited
    lab.counts["audit_invalid"] += rep.n_invalid
    lab.timing["audit_s"] += time.perf_counter() - t0
