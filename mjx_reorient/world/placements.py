"""Reorientation pose candidates: stable placements of an object on the table (the paper's RPG).

Stable placements come from :func:`trimesh.poses.compute_stable_poses`, the probability that the
centre of mass falls onto each face of the convex hull, computed on the hull of the object's true
surface (``ObjectModel.support``): a rigid body rests on its convex hull, and every collision
piece (a CoACD piece of a user mesh included) lies inside that hull, so a concave object's
cavities change nothing here. Placements that are the same up to a symmetry of
the object (e.g. the side facets of a polygonal cylinder) are merged, and unlikely or barely stable
ones dropped. :func:`candidate_poses` samples ``m`` of them, rotates each about the vertical by
``n`` equally spaced angles at the start's (x, y), and appends the goal pose.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

from mjx_reorient.geometry import check_pose, matrix_to_pose, pose_to_matrix
from mjx_reorient.world.objects import ObjectModel

__all__ = [
    "StablePlacements",
    "CandidateSet",
    "stable_placements",
    "resting_orientations",
    "candidate_set",
    "candidate_poses",
    "resting_height",
    "check_resting",
    "support_margin",
    "is_statically_stable",
    "measure_stability",
    "settle",
    "tilted",
]

MERGE_ANGLE_DEG = 10.0
"""Placements whose downward normals (object frame) differ by less than this are one placement."""

MIN_PROB = 0.015
"""Merged placements less likely than this are dropped (unstable in practice)."""

MIN_TIP_ANGLE_DEG = 4.0
"""Placements that tip over after a tilt smaller than this are dropped."""


@dataclass(frozen=True, eq=False)
class StablePlacements:
    """Distinct stable resting orientations of one object on a horizontal table.

    Every field has one row per placement, ``K`` rows, most probable first.
    """

    rotations: np.ndarray
    """Object-frame -> world rotations resting the object on the table, shape (K, 3, 3)."""
    heights: np.ndarray
    """z of the object frame origin so the lowest point touches the table, shape (K,), [m]."""
    probs: np.ndarray
    """Probability of landing in each placement (merged, renormalised over kept ones), (K,)."""
    normals: np.ndarray
    """Downward face normal in the object frame, shape (K, 3)."""
    tip_angles: np.ndarray
    """Smallest tilt that would topple the object, shape (K,), [rad]."""

    def __len__(self) -> int:
        return len(self.probs)


@dataclass(frozen=True, eq=False)
class CandidateSet:
    """Reorientation pose candidates: ``m * n`` stable placements plus the goal as the last row."""

    poses: np.ndarray
    """Object poses ``[x, y, z, qw, qx, qy, qz]``, shape (N, 7), [m]."""
    normal_index: np.ndarray
    """Row of :class:`StablePlacements` each candidate rests on (-1 for the goal), shape (N,)."""
    angle_index: np.ndarray
    """Which of the ``n`` rotations about the vertical (-1 for the goal), shape (N,)."""
    is_goal: np.ndarray
    """True for the goal row, shape (N,) bool."""


def resting_height(obj: ObjectModel, rotation: np.ndarray, table_height: float = 0.0) -> float:
    """z [m] of the object frame origin that puts its lowest point (hulls and mesh) on the table.

    Args:
        rotation: object-frame -> world rotation, shape (3, 3).
    """
    z = obj.support @ np.asarray(rotation)[2]
    return float(table_height - z.min())


def _world_support(obj: ObjectModel, pose) -> np.ndarray:
    t = pose_to_matrix(np.asarray(pose, dtype=float))
    return obj.support @ t[:3, :3].T + t[:3, 3]


def check_resting(
    obj: ObjectModel, pose, table_height: float = 0.0, tol: float = 1e-3
) -> str | None:
    """None if ``pose`` rests on the table (lowest point within ``tol`` [m]), else the reason."""
    p = check_pose(pose)
    gap = float(_world_support(obj, p)[:, 2].min() - table_height)
    if gap > tol:
        return f"floating {gap * 1e3:.1f} mm above the table"
    if gap < -tol:
        return f"penetrating the table by {-gap * 1e3:.1f} mm"
    return None


def support_margin(obj: ObjectModel, pose, table_height: float = 0.0, tol: float = 1e-3) -> float:
    """Signed distance [m] from the centre of mass's vertical projection to the support polygon's
    boundary (positive inside), for the points within ``tol`` of the lowest point."""
    pts = _world_support(obj, check_pose(pose))
    com = pose_to_matrix(np.asarray(pose, float))[:3, :3] @ obj.com + np.asarray(pose, float)[:3]
    low = pts[pts[:, 2] <= pts[:, 2].min() + tol][:, :2]
    try:
        hull = ConvexHull(low)
    except (QhullError, ValueError):
        # One point or a line: the centre of mass must be on it, with no margin.
        d = np.linalg.norm(low - com[:2], axis=1).min() if len(low) else np.inf
        return -float(d)
    # hull.equations: n . x + c <= 0 inside, n unit.
    return float(-(hull.equations[:, :2] @ com[:2] + hull.equations[:, 2]).max())


def is_statically_stable(
    obj: ObjectModel, pose, table_height: float = 0.0, tol: float = 1e-3, margin: float = 0.0
) -> bool:
    """True if ``pose`` rests on the table and its centre of mass projects inside the support
    polygon with at least ``margin`` [m] to spare."""
    if check_resting(obj, pose, table_height, tol) is not None:
        return False
    return support_margin(obj, pose, table_height, tol) > margin


def _descriptor(points: np.ndarray, com: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Shape of the placed point set, invariant to rotations about the vertical through the COM."""
    p = (points - com) @ rot.T
    z = np.sort(p[:, 2] - p[:, 2].min())
    r = np.sort(np.linalg.norm(p[:, :2], axis=1))
    return np.concatenate([z, r, [-(p[:, 2].min())]])


@functools.lru_cache(maxsize=256)
def _raw_stable_poses(obj: ObjectModel) -> tuple[np.ndarray, np.ndarray]:
    """trimesh's stable poses of the hull of the true surface: (F, 4, 4) and (F,) probabilities."""
    cvh = trimesh.convex.convex_hull(obj.support)
    tfs, probs = trimesh.poses.compute_stable_poses(cvh, center_mass=obj.com)
    return np.asarray(tfs), np.asarray(probs)


def _stable_placements(obj: ObjectModel, max_poses: int | None) -> StablePlacements:
    tfs, probs = _raw_stable_poses(obj)
    rots = np.asarray(tfs)[:, :3, :3]
    normals = -rots[:, 2, :]  # row 2 of R maps the object frame onto world z; the face points down
    scale = float(np.ptp(obj.support, axis=0).max())
    cos_merge = np.cos(np.deg2rad(MERGE_ANGLE_DEG))
    descs = [_descriptor(obj.support, obj.com, r) for r in rots]
    groups: list[list[int]] = []
    for i in range(len(probs)):  # sorted by probability: the first of a group represents it
        for g in groups:
            j = g[0]
            same_normal = normals[i] @ normals[j] > cos_merge
            same_shape = np.abs(descs[i] - descs[j]).max() < 2e-3 * max(scale, 0.01)
            if same_normal or same_shape:
                g.append(i)
                break
        else:
            groups.append([i])
    keep_rot, keep_prob, keep_n, keep_tip = [], [], [], []
    for g in groups:
        p = float(probs[g].sum())
        r = rots[g[0]]
        quat = Rotation.from_matrix(r).as_quat(scalar_first=True)
        pose = np.concatenate([[0.0, 0.0, resting_height(obj, r)], quat])
        com_h = float(r[2] @ obj.com + pose[2])
        tip = np.arctan2(max(support_margin(obj, pose), 0.0), max(com_h, 1e-9))
        if p < MIN_PROB or tip < np.deg2rad(MIN_TIP_ANGLE_DEG):
            continue
        keep_rot.append(r)
        keep_prob.append(p)
        keep_n.append(normals[g[0]])
        keep_tip.append(tip)
    if not keep_rot:  # never leave an object without placements: keep the most probable one
        g = groups[0]
        keep_rot, keep_prob, keep_n, keep_tip = [rots[g[0]]], [1.0], [normals[g[0]]], [0.0]
    order = np.argsort(-np.asarray(keep_prob), kind="stable")
    if max_poses is not None:
        order = order[:max_poses]
    rot = np.asarray(keep_rot)[order]
    prob = np.asarray(keep_prob)[order]
    return StablePlacements(
        rotations=rot,
        heights=np.array([resting_height(obj, r) for r in rot]),
        probs=prob / prob.sum(),
        normals=np.asarray(keep_n)[order],
        tip_angles=np.asarray(keep_tip)[order],
    )


@functools.lru_cache(maxsize=512)
def _cached_placements(obj: ObjectModel, max_poses: int | None) -> StablePlacements:
    return _stable_placements(obj, max_poses)


def stable_placements(
    obj: ObjectModel, table_height: float = 0.0, max_poses: int | None = None
) -> StablePlacements:
    """Distinct stable resting orientations of ``obj`` on a table at ``table_height`` [m].

    Args:
        obj: the object.
        table_height: z of the table top, [m].
        max_poses: keep at most this many (the most probable); None keeps all.
    """
    base = _cached_placements(obj, max_poses)
    if table_height == 0.0:
        return base
    return StablePlacements(
        rotations=base.rotations,
        heights=base.heights + table_height,
        probs=base.probs,
        normals=base.normals,
        tip_angles=base.tip_angles,
    )


@functools.lru_cache(maxsize=256)
def _cached_resting(obj: ObjectModel, min_tip_deg: float) -> StablePlacements:
    tfs, probs = _raw_stable_poses(obj)
    rots, keep_p, tips = [], [], []
    for r, p in zip(np.asarray(tfs)[:, :3, :3], probs, strict=True):
        quat = Rotation.from_matrix(r).as_quat(scalar_first=True)
        pose = np.concatenate([[0.0, 0.0, resting_height(obj, r)], quat])
        com_h = float(r[2] @ obj.com + pose[2])
        tip = np.arctan2(max(support_margin(obj, pose), 0.0), max(com_h, 1e-9))
        if tip >= np.deg2rad(min_tip_deg):
            rots.append(r)
            keep_p.append(float(p))
            tips.append(tip)
    if not rots:
        return _cached_placements(obj, None)
    rot = np.asarray(rots)
    prob = np.asarray(keep_p)
    return StablePlacements(
        rotations=rot,
        heights=np.array([resting_height(obj, r) for r in rot]),
        probs=prob / prob.sum(),
        normals=-rot[:, 2, :],
        tip_angles=np.asarray(tips),
    )


def resting_orientations(
    obj: ObjectModel, table_height: float = 0.0, min_tip_deg: float = 2.0
) -> StablePlacements:
    """Every face of the convex hull the object rests on, unmerged (most probable first).

    Unlike :func:`stable_placements`, faces that are alike by a symmetry of the shape are kept
    apart (a lying bottle rests on each of its side facets, at each roll, and an object's grasps
    are not symmetric), no face is dropped for being unlikely, and only faces that tip over after
    a tilt below ``min_tip_deg`` [deg] are dropped.
    """
    base = _cached_resting(obj, float(min_tip_deg))
    if table_height == 0.0:
        return base
    return dataclasses.replace(base, heights=base.heights + table_height)


def candidate_set(
    obj: ObjectModel,
    start_pose,
    goal_pose,
    table_height: float = 0.0,
    m: int = 5,
    n: int = 6,
    seed: int | None = 0,
) -> CandidateSet:
    """The reorientation candidate set of the paper: ``m`` normals x ``n`` yaw angles, plus goal.

    Args:
        obj: the object.
        start_pose: (7,) initial object pose; candidates take its (x, y).
        goal_pose: (7,) goal pose, appended as the last row.
        table_height: z of the table top, [m].
        m: number of stable normals; all of them if the object has fewer.
        n: rotations about the vertical per normal, by angles ``2 pi k / n`` [rad].
        seed: normals are drawn without replacement with probability weights from
            ``numpy.random.default_rng(seed)``; None takes the ``m`` most probable.

    Returns:
        ``min(m, K) * n + 1`` rows.
    """
    start = check_pose(start_pose, "start pose")
    goal = check_pose(goal_pose, "goal pose")
    sp = stable_placements(obj, table_height)
    k = min(int(m), len(sp))
    if seed is None or k == len(sp):
        chosen = np.arange(k)
    else:
        rng = np.random.default_rng(seed)
        chosen = np.sort(rng.choice(len(sp), size=k, replace=False, p=sp.probs))
    yaw = 2.0 * np.pi * np.arange(n) / n
    rz = Rotation.from_euler("z", yaw[:, None]).as_matrix()  # (n, 3, 3)
    rows, nidx, aidx = [], [], []
    for i in chosen:
        for a in range(n):
            r = rz[a] @ sp.rotations[i]
            t = np.eye(4)
            t[:3, :3] = r
            t[:3, 3] = [start[0], start[1], sp.heights[i]]
            rows.append(matrix_to_pose(t))
            nidx.append(i)
            aidx.append(a)
    rows.append(goal)
    nidx.append(-1)
    aidx.append(-1)
    is_goal = np.zeros(len(rows), dtype=bool)
    is_goal[-1] = True
    return CandidateSet(
        poses=np.asarray(rows),
        normal_index=np.asarray(nidx),
        angle_index=np.asarray(aidx),
        is_goal=is_goal,
    )


def candidate_poses(
    obj: ObjectModel,
    start_pose,
    goal_pose,
    table_height: float = 0.0,
    m: int = 5,
    n: int = 6,
    seed: int | None = 0,
) -> np.ndarray:
    """Poses of :func:`candidate_set`, shape (N, 7), the goal last."""
    return candidate_set(obj, start_pose, goal_pose, table_height, m, n, seed).poses


# ---------------------------------------------------------------------------------------------
# Checking placements in simulation


def settle_scene(obj: ObjectModel, pose, table_height: float = 0.0):
    """A MuJoCo model of ``obj`` as a free body at ``pose`` on a table box (top at table_height)."""
    import mujoco

    from mjx_reorient.world.objects import add_object_to_spec

    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.option.impratio = 10.0
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.5, 0.5, 0.05],
        pos=[0.0, 0.0, table_height - 0.05],
        friction=[1.0, 0.005, 0.0001],
    )
    add_object_to_spec(spec, obj, "object", pose, free=True, visual=False)
    return spec.compile()


def tilted(obj: ObjectModel, pose, angle: float, axis_angle: float, table_height: float = 0.0):
    """``pose`` tilted by ``angle`` [rad] about a horizontal axis at ``axis_angle`` [rad] from x
    through the centre of mass, then lowered or raised to rest on the table. Shape (7,)."""
    t = pose_to_matrix(np.asarray(pose, float))
    axis = np.array([np.cos(axis_angle), np.sin(axis_angle), 0.0])
    tilt = Rotation.from_rotvec(angle * axis).as_matrix()
    com = t[:3, :3] @ obj.com + t[:3, 3]
    out = np.eye(4)
    out[:3, :3] = tilt @ t[:3, :3]
    out[:3, 3] = com - out[:3, :3] @ obj.com
    out[2, 3] = resting_height(obj, out[:3, :3], table_height)
    return matrix_to_pose(out)


def settle(
    obj: ObjectModel,
    pose,
    table_height: float = 0.0,
    duration: float = 1.0,
    release_pose=None,
):
    """Simulate ``obj`` released at ``release_pose`` (default ``pose``) on a table box for
    ``duration`` [s].

    Returns:
        (translation [m], rotation [rad]) of the final pose relative to ``pose``.
    """
    import mujoco

    from mjx_reorient.geometry import quat_to_matrix, rotation_angle

    start = pose if release_pose is None else release_pose
    model = settle_scene(obj, start, table_height)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for _ in range(int(round(duration / model.opt.timestep))):
        mujoco.mj_step(model, data)
    p0 = np.asarray(pose, float)
    q = data.qpos[:7]
    dt = float(np.linalg.norm(q[:3] - p0[:3]))
    dr = float(rotation_angle(quat_to_matrix(p0[3:]), quat_to_matrix(q[3:])))
    return dt, dr


def measure_stability(
    names=None,
    m: int = 5,
    n: int = 6,
    max_translation: float = 5e-3,
    max_rotation: float = np.deg2rad(3.0),
    duration: float = 1.0,
    tilt: float = np.deg2rad(1.0),
    seed: int = 0,
) -> dict:
    """Settle every non-goal candidate of library objects in MuJoCo and count those that stay put.

    Args:
        names: library names (default: the whole library).
        max_translation: [m]; max_rotation: [rad]; thresholds for "stayed".
        duration: simulated time per candidate, [s].
        tilt: each candidate is released tilted by this angle [rad] about a random horizontal
            axis (as a robot would place it, imperfectly); 0 releases it exactly.
        seed: seed of the tilt axes.

    Returns:
        ``{"fraction", "stable", "total", "seconds", "failures": [(name, row, dt, dr), ...],
        "candidate_seconds": mean time to build one candidate set}``.
    """
    from mjx_reorient.world.library import library_names, load_library_object

    names = library_names() if names is None else list(names)
    t0 = time.perf_counter()
    total = stable = 0
    failures = []
    cand_time = 0.0
    start = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(seed)
    for name in names:
        obj = load_library_object(name)
        tc = time.perf_counter()
        cs = candidate_set(obj, start, start, m=m, n=n)
        cand_time += time.perf_counter() - tc
        for row in np.flatnonzero(~cs.is_goal):
            release = tilted(obj, cs.poses[row], tilt, rng.uniform(0.0, 2.0 * np.pi))
            dt, dr = settle(obj, cs.poses[row], duration=duration, release_pose=release)
            total += 1
            if dt < max_translation and dr < max_rotation:
                stable += 1
            else:
                failures.append((name, int(row), dt, dr))
    return {
        "fraction": stable / max(total, 1),
        "stable": stable,
        "total": total,
        "seconds": time.perf_counter() - t0,
        "candidate_seconds": cand_time / max(len(names), 1),
        "failures": failures,
    }
