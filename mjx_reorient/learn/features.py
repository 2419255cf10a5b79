"""Scene point clouds for the Reorientation Pose Planner (numpy and trimesh only, no jax).

The paper's RPP sees, for every candidate pose, "a scene point cloud in which the known object is
placed on the table with the corresponding pose". Here a cloud has a fixed size ``P``: ``n_object``
points on the object's surface at the pose, and ``P - n_object`` points of the environment (the
table top and the clutter's surfaces) within ``window`` of the object's centre. Points are in the
robot base frame, since where the object sits decides what the arm can reach. Each point carries a
fourth channel, 1 on the object and 0 elsewhere.

Sampling is done once per problem (object surface in its own frame, a pool of table and clutter
points in the world) and every candidate cloud is a rigid transform plus a deterministic
selection from the pool, so building the 31 clouds of a problem is cheap and repeatable by seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import pose_to_matrix
from mjx_reorient.world.problem import Problem

__all__ = [
    "CloudConfig",
    "ProblemClouds",
    "SceneSampler",
    "problem_clouds",
    "fps_order",
    "group_indices",
    "cloud_config",
    "POINT_DIM",
]

POINT_DIM = 4
"""Channels per point: x, y, z in [m] (robot base frame) and the object flag (1 or 0)."""


@dataclass(frozen=True)
class CloudConfig:
    """How a candidate's scene cloud is sampled."""

    n_points: int = 512
    """Points per cloud ``P`` (object plus environment)."""
    n_object: int = 256
    """Of them, points on the object's surface."""
    window: float = 0.2
    """Half width in [m] of the square around the object's centre that environment points come from."""
    n_pool_table: int = 4096
    """Table-top points sampled once per problem (uniform over the table)."""
    n_pool_clutter: int = 512
    """Surface points sampled once per clutter item."""
    n_fps: int = 256
    """Leading points of each cloud put in farthest-point order (at least the network's first
    number of sampled centres)."""

    def __post_init__(self):
        if not 0 < self.n_object < self.n_points:
            raise InvalidConfig(
                f"CloudConfig: need 0 < n_object < n_points, got {self.n_object}, {self.n_points}"
            )
        if not 0 < self.n_fps <= self.n_points:
            raise InvalidConfig(
                f"CloudConfig: need 0 < n_fps <= n_points, got {self.n_fps}, {self.n_points}"
            )
        if not (np.isfinite(self.window) and self.window > 0):
            raise InvalidConfig(f"CloudConfig.window must be > 0 [m], got {self.window!r}")


@dataclass(frozen=True)
class ProblemClouds:
    """The RPP's input for one problem."""

    init: np.ndarray
    """Cloud with the object at the start pose, shape (P, 4) float32."""
    candidates: np.ndarray
    """One cloud per candidate pose (the goal last), shape (K, P, 4) float32."""

    @property
    def goal(self) -> np.ndarray:
        """Cloud with the object at the goal pose, shape (P, 4)."""
        return self.candidates[-1]


def _clutter_points(c, n: int, seed: int) -> np.ndarray:
    """(n, 3) surface points of a clutter item in the world (sampled in its own frame)."""
    if c.half_size is not None:
        mesh = trimesh.creation.box(extents=2.0 * np.asarray(c.half_size))
    else:
        mesh = c.obj.mesh
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    t = pose_to_matrix(c.pose)
    return np.asarray(pts) @ t[:3, :3].T + t[:3, 3]


class SceneSampler:
    """Samples a problem's object surface and environment pool once; clouds per pose after.

    Args:
        problem: the problem (object, table, clutter).
        config: cloud sizes.
        seed: seed of every random draw (surface samples, selections).
    """

    def __init__(self, problem: Problem, config: CloudConfig = CloudConfig(), seed: int = 0):
        self.problem = problem
        self.config = config
        self.seed = int(seed)
        rng = np.random.default_rng([self.seed, 0])
        pts, _ = trimesh.sample.sample_surface(
            problem.obj.mesh, config.n_object, seed=int(rng.integers(2**31))
        )
        self.object_points = np.asarray(pts, dtype=float)
        tab = problem.table
        lo = np.asarray(tab.center) - np.asarray(tab.half_size)
        hi = np.asarray(tab.center) + np.asarray(tab.half_size)
        xy = rng.uniform(lo, hi, size=(config.n_pool_table, 2))
        pool = [np.column_stack([xy, np.full(len(xy), tab.height)])]
        for c in problem.clutter:
            pool.append(_clutter_points(c, config.n_pool_clutter, int(rng.integers(2**31))))
        self.pool = np.concatenate(pool)

    def cloud(self, pose: np.ndarray, index: int = 0) -> np.ndarray:
        """Scene cloud (P, 4) float32 with the object at ``pose`` (7,).

        ``index`` names the draw (e.g. the candidate's row), so each pose's selection of
        environment points is fixed by ``(seed, index)``.
        """
        cfg = self.config
        t = pose_to_matrix(np.asarray(pose, dtype=float))
        obj = self.object_points @ t[:3, :3].T + t[:3, 3]
        centre = obj[:, :2].mean(0)
        near = np.flatnonzero(np.all(np.abs(self.pool[:, :2] - centre) <= cfg.window, axis=1))
        n_env = cfg.n_points - cfg.n_object
        rng = np.random.default_rng([self.seed, 1, int(index)])
        if len(near) == 0:  # object beyond the table edge: environment points at the table
            env = np.repeat(obj[:1] * [1, 1, 0], n_env, axis=0)
        else:
            env = self.pool[rng.choice(near, size=n_env, replace=len(near) < n_env)]
        out = np.zeros((cfg.n_points, 4), dtype=np.float32)
        out[: cfg.n_object, :3] = obj
        out[: cfg.n_object, 3] = 1.0
        out[cfg.n_object :, :3] = env
        return out


def fps_order(clouds: np.ndarray, n_first: int) -> np.ndarray:
    """Reorder clouds so their first ``n_first`` points are in farthest-point-sampling order.

    FPS starts at point 0 and repeatedly takes the point farthest from those taken; its prefixes
    are FPS samples of every smaller size, so a network that takes the first ``S`` points as
    centres (:mod:`mjx_reorient.learn.rpp`) samples by FPS at every stage. The remaining points
    follow in their original order.

    Args:
        clouds: (B, P, C) clouds, positions in the first 3 channels.
        n_first: how many points to order (<= P).

    Returns:
        (B, P, C) reordered copy.
    """
    b, p, _ = clouds.shape
    xyz = clouds[..., :3].astype(np.float64)
    chosen = np.zeros((b, n_first), dtype=int)
    d = np.full((b, p), np.inf)
    rows = np.arange(b)
    cur = np.zeros(b, dtype=int)
    for i in range(n_first):
        chosen[:, i] = cur
        d = np.minimum(d, np.sum((xyz - xyz[rows, cur][:, None]) ** 2, axis=-1))
        d[rows, cur] = -1.0
        cur = np.argmax(d, axis=1)
    rest = np.ones((b, p), bool)
    rest[rows[:, None], chosen] = False
    order = np.concatenate([chosen, np.nonzero(rest)[1].reshape(b, p - n_first)], axis=1)
    return np.take_along_axis(clouds, order[..., None], axis=1)


def group_indices(clouds: np.ndarray, n_groups, k: int) -> tuple[np.ndarray, ...]:
    """The Neighbor Embedding's kNN groups of clouds in farthest-point order.

    Stage ``i`` takes the first ``S_i = n_groups[i]`` points of the previous stage's points (the
    cloud itself for stage 0) as centres and the ``k`` nearest of those points to each centre.

    Args:
        clouds: (B, P, C) clouds (:func:`fps_order` applied), positions in channels 0-2.
        n_groups: centres per stage, non-increasing, the first <= P.
        k: neighbours per centre (<= the number of points of the stage's input).

    Returns:
        One (B, S_i, k) int32 array per stage; rows index the stage's input points.
    """
    xyz = clouds[..., :3].astype(np.float32)
    out = []
    n_prev = xyz.shape[1]
    for s in n_groups:
        s = int(s)
        if not 0 < s <= n_prev or k > n_prev:
            raise InvalidConfig(
                f"n_groups {tuple(n_groups)} and k={k} do not fit clouds of {xyz.shape[1]} points"
            )
        pts = xyz[:, :n_prev]
        sq = np.einsum("bnc,bnc->bn", pts, pts)
        # squared distances (B, s, n_prev) by |a|^2 + |b|^2 - 2 a.b (one batched matmul)
        d2 = sq[:, :s, None] + sq[:, None, :] - 2.0 * pts[:, :s] @ pts.transpose(0, 2, 1)
        out.append(np.argpartition(d2, k - 1, axis=-1)[..., :k].astype(np.int32))
        n_prev = s
    return tuple(out)


def cloud_config(network: dict) -> CloudConfig:
    """The :class:`CloudConfig` an RPP network was trained with, from its network config
    (:func:`mjx_reorient.learn.rpp.network_config`): half the points on the object."""
    p = int(network["n_points"])
    return CloudConfig(
        n_points=p,
        n_object=int(network.get("n_object", p // 2)),
        window=float(network.get("window", CloudConfig.window)),
        n_fps=int(network["n_groups"][0]),
    )


def problem_clouds(
    problem: Problem, candidates: np.ndarray, config: CloudConfig = CloudConfig(), seed: int = 0
) -> ProblemClouds:
    """The clouds of the start pose and of every candidate (rows of ``candidates`` (K, 7), goal last)."""
    s = SceneSampler(problem, config, seed)
    clouds = np.stack(
        [s.cloud(problem.start_pose, 0)]
        + [s.cloud(p, k + 1) for k, p in enumerate(np.asarray(candidates))]
    )
    clouds = fps_order(clouds, config.n_fps)
    return ProblemClouds(init=clouds[0], candidates=clouds[1:])
