"""A fast RPP: Q-values of candidate poses from a few geometric features per candidate (numpy only).

The paper's RPP (:mod:`mjx_reorient.learn.rpp`, a point-cloud transformer) takes 5-10 s per
problem in numpy on this CPU, longer than the anytime solver takes to its first plan, and picked
the best candidate of its own teacher's reward table in 29% of held-out problems (issue 15). This
one scores each candidate from what makes a reorientation work here: grasps the hand can take both
at the start and at the candidate, and both at the candidate and at the goal.

Features of candidate row ``k`` (goal last; for the goal row, "the candidate" is the goal and the
pair ``(start, goal)`` is the direct sequence), :data:`FEATURES`:

* per pose, ``n_check`` of the object's grasps (object frame, at most ``max_width`` wide, evenly
  over the quality order) whose approach is not from below (world approach z <=
  ``max_approach_up``), whose tcp is ``min_tcp_height`` above the table and whose hand boxes clear
  the table (closed, opened, and backed off ``pregrasp``): the grasp filter's numpy steps, without
  clutter or IK; then the number of
  grasps kept at both the start and ``k`` and at both ``k`` and the goal (log1p), the smaller of
  the two, and the best product of the grasps' qualities among each;
* the rotation angles start -> ``k`` and ``k`` -> goal, the candidate's rank in the placement
  order (normal index / m, yaw index / n), a goal-row flag;
* the candidate's distance from the robot base (xy), its height, the nearest clutter item (xy)
  and the object's sorted extents.

All K rows in one pass: (K, 3) x (3, G) products, well under a millisecond per problem on top of
the grasps (which the solver has already computed: pass ``grasps``). The network is an MLP
``F -> hidden -> 1`` applied to every row; trained by :mod:`mjx_reorient.learn.rpp_feat_train`.
"""

from __future__ import annotations

import numpy as np

from mjx_reorient.errors import InvalidModel
from mjx_reorient.geometry import pose_to_matrix

__all__ = ["FEATURES", "KIND", "candidate_features", "FeatRPP", "solver_grasps"]

KIND = "rpp_feat"
"""``networks.rpp.kind`` of a model with this RPP."""

FEATURES = (
    "log_n_start_k", "log_n_k_goal", "log_n_min", "log_n_direct", "q_start_k", "q_k_goal",
    "rot_start_k", "rot_k_goal", "normal_rank", "yaw_rank", "is_goal",
    "radius", "height", "clutter_dist", "ext0", "ext1", "ext2",
)  # fmt: skip
"""Names of the feature columns, in order."""


def solver_grasps(problem):
    """The object's grasps as the solvers' grasp table holds them (same config: in-memory cached
    per process, so this costs nothing after the table is built)."""
    from mjx_reorient.motion import grasps as grasplib
    from mjx_reorient.motion.collision import DEFAULT_PADDING
    from mjx_reorient.motion.grasp_table import default_grasp_config
    from mjx_reorient.motion.sequence import SequenceConfig

    cfg = default_grasp_config(DEFAULT_PADDING, SequenceConfig())
    return grasplib.object_grasps(problem.obj, cfg)


def _rot_angle(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """Angles [rad] between rotation matrices ra (K, 3, 3) and rb (K, 3, 3)."""
    tr = np.einsum("kij,kij->k", ra, rb)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def candidate_features(
    problem,
    candidates: np.ndarray,
    grasps,
    m: int = 5,
    n: int = 6,
    max_width: float = 0.07,
    n_check: int = 512,
    pregrasp: float = 0.08,
) -> np.ndarray:
    """(K, F) float32 features (:data:`FEATURES`) of candidates (K, 7), the goal last."""
    from mjx_reorient.motion.grasp_filter import hand_corners
    from mjx_reorient.motion.grasps import GraspConfig
    from mjx_reorient.world.robot import FINGER_MAX

    gcfg = GraspConfig()  # the filter's first step: its default limits
    cands = np.asarray(candidates, float)
    k = len(cands)
    tcp = np.asarray(grasps.tcp, float)  # (G, 4, 4) object frame
    usable = np.asarray(grasps.width) <= max_width
    qual = np.asarray(grasps.quality, float)
    top = float(problem.table.height)
    poses = np.concatenate([np.asarray(problem.start_pose, float)[None], cands])  # (1 + K, 7)
    mats = np.stack([pose_to_matrix(p) for p in poses])  # (1 + K, 4, 4)
    r3 = mats[:, 2, :3]  # world z row of each pose's rotation
    az = r3 @ tcp[:, :3, 2].T  # (1 + K, G) world z of the approach axis
    hz = r3 @ tcp[:, :3, 3].T + mats[:, 2, 3, None]  # (1 + K, G) tcp height
    ok = (az <= gcfg.max_approach_up) & (hz >= top + gcfg.min_tcp_height) & usable[None]
    # The filter's second step on ``n_check`` usable grasps spread evenly over the quality order
    # (the solver's shared grasps may lie anywhere in it): the hand's boxes (closed on the
    # object, opened for the approach, and backed off by the pre-grasp distance) clear of the
    # table plane. The grasps not checked count as blocked.
    rows = np.flatnonzero(usable)
    rows = rows[np.unique(np.linspace(0, len(rows) - 1, min(n_check, len(rows))).astype(int))]
    keep = np.zeros_like(ok)
    if rows.size:
        wt = mats[:, None] @ tcp[rows][None]  # (1 + K, R, 4, 4)
        flat = wt.reshape(-1, 4, 4)
        close = np.minimum(np.asarray(grasps.width)[rows] / 2.0 + gcfg.clearance, FINGER_MAX)
        close = np.tile(close, len(mats))
        wide = np.maximum(close, gcfg.approach_opening)
        low = np.minimum(
            hand_corners(flat, close)[:, 2].min(axis=(1, 2)),
            hand_corners(flat, wide, back=pregrasp)[:, 2].min(axis=(1, 2)),
        ).reshape(len(mats), rows.size)
        keep[:, rows] = low >= top + gcfg.hand_margin
    ok &= keep
    s, c, g = ok[0], ok[1:], ok[-1]  # start, candidates, goal
    sk = s[None] & c
    kg = c & g[None]
    sk[-1] = s & g  # the goal row: the direct sequence's grasps
    kg[-1] = s & g
    n_sk, n_kg = sk.sum(1), kg.sum(1)
    qmax = lambda msk: np.where(msk, qual[None], 0.0).max(1)  # noqa: E731
    rots = mats[:, :3, :3]
    rot_sk = _rot_angle(np.broadcast_to(rots[0], (k, 3, 3)), rots[1:])
    rot_kg = _rot_angle(rots[1:], np.broadcast_to(rots[-1], (k, 3, 3)))
    rot_sk[-1] = _rot_angle(rots[:1], rots[-1:])[0]
    rot_kg[-1] = 0.0
    idx = np.arange(k)
    normal = np.where(idx < k - 1, (idx // max(n, 1)) / max(m, 1), -1.0 / max(m, 1))
    yaw = np.where(idx < k - 1, (idx % max(n, 1)) / max(n, 1), 0.0)
    xy = cands[:, :2]
    clutter = [np.asarray(it.pose, float)[:2] for it in getattr(problem, "clutter", ())]
    if clutter:
        cd = np.linalg.norm(xy[:, None] - np.asarray(clutter)[None], axis=2).min(1)
    else:
        cd = np.full(k, 1.0)
    ext = np.sort(np.asarray(problem.obj.mesh.extents, float))
    f = np.column_stack(
        [
            np.log1p(n_sk),
            np.log1p(n_kg),
            np.log1p(np.minimum(n_sk, n_kg)),
            np.full(k, np.log1p((s & g).sum())),
            qmax(sk),
            qmax(kg),
            rot_sk,
            rot_kg,
            normal,
            yaw,
            (idx == k - 1).astype(float),
            np.linalg.norm(xy, axis=1),
            cands[:, 2] - top,
            np.minimum(cd, 1.0),
            np.broadcast_to(ext, (k, 3)),
        ]
    )
    return f.astype(np.float32)


class FeatRPP:
    """The MLP on :func:`candidate_features` (numpy forward; standardisation folded in).

    Args:
        network: ``{"kind": "rpp_feat", "features": [...], "hidden": [...], "m", "n"}``.
        weights: ``x_mean``, ``x_std`` (F,), ``Dense_i/kernel`` / ``Dense_i/bias``.
    """

    def __init__(self, network: dict, weights: dict[str, np.ndarray]):
        if network.get("kind") != KIND:
            raise InvalidModel(f"RPP network kind {network.get('kind')!r} is not {KIND!r}")
        if list(network.get("features", [])) != list(FEATURES):
            raise InvalidModel("RPP features of the model differ from this version's")
        self.net = network
        w = {k.removeprefix("params/"): np.asarray(v, np.float32) for k, v in weights.items()}
        n_layers = len(network["hidden"]) + 1
        try:
            self.kernels = [w[f"Dense_{i}/kernel"] for i in range(n_layers)]
            self.biases = [w[f"Dense_{i}/bias"] for i in range(n_layers)]
            self.mu, self.sd = w["x_mean"], w["x_std"]
        except KeyError as e:
            raise InvalidModel(f"RPP weights: missing array {e.args[0]!r}") from None
        if self.kernels[0].shape[0] != len(FEATURES):
            raise InvalidModel(f"RPP weights: input width {self.kernels[0].shape[0]}")

    def q_features(self, f: np.ndarray) -> np.ndarray:
        """(K,) Q-values of features (K, F)."""
        h = (np.asarray(f, np.float32) - self.mu) / self.sd
        for i, (kk, b) in enumerate(zip(self.kernels, self.biases, strict=True)):
            h = h @ kk + b
            if i < len(self.kernels) - 1:
                h = np.maximum(h, 0.0)
        return h[:, 0]

    def q(self, problem, candidates: np.ndarray, grasps=None, **_) -> np.ndarray:
        """Q-values (K,) of ``candidates`` (K, 7), the goal last; ``grasps``: the object's grasp
        set (the solver's table's; default :func:`solver_grasps`)."""
        gs = solver_grasps(problem) if grasps is None else grasps
        f = candidate_features(
            problem, candidates, gs, int(self.net.get("m", 5)), int(self.net.get("n", 6))
        )
        return self.q_features(f)
