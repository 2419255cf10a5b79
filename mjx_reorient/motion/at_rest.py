"""Whether the object rests at a pose: a short MuJoCo settle of the object alone on the table.

A kinematic plan sets the object down exactly at the goal and opens the hand; in physics
(:func:`~mjx_reorient.motion.execution.execute_plan`) it then settles under gravity. A goal the
object does not rest at (a lumpy object on a marginal face, a lying bottle at a roll it does not
keep) makes every plan end away from it: on novel_dev n037_lumpy's goal the object alone settles
11.1 deg away, beyond the 10 deg that ``execute`` accepts. :func:`settle` simulates exactly that:
the object alone, released at rest at the pose, on a table top of the scene's friction, with the
physics options of the scene (timestep, impratio, cone, integrator) and of ``execute`` (noslip
iterations), until it is still (or ``max_time``); the drift from the pose is the answer.

The dynamics of an object alone on a flat table do not depend on where on the table it is nor
on its yaw, so the pose is moved to the table's origin at a canonical yaw before the run (one
run serves every yaw and spot of a resting orientation); the result is cached in memory and on
disk (:mod:`mjx_reorient.diskcache`, ``rest/<sha256>.npz``) by the object's collision pieces,
mass properties, the pose relative to the table top and the settings. Clutter is not simulated
(a pose penetrating it is the solvers' ``*_touches_clutter`` verdict).
"""

from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from mjx_reorient.diskcache import cache_dir, read_npz, write_npz
from mjx_reorient.geometry import check_pose, matrix_to_quat, quat_to_matrix, rotation_angle
from mjx_reorient.motion.execution_config import ExecConfig
from mjx_reorient.world import robot
from mjx_reorient.world.objects import add_object_to_spec

__all__ = ["RestResult", "STATIC_MARGIN", "TOL", "VERSION", "settle", "static_margin"]

VERSION = 1
"""Part of the cache key: bump when the simulation changes."""

_EXEC = ExecConfig()
TOL = (_EXEC.pos_tol, _EXEC.rot_tol)
"""[m], [rad]: within these of the pose the object counts at rest (``execute``'s goal test)."""

SUPPORT_BAND = 1e-3
"""[m] collision-piece vertices this close to the lowest one make the support polygon."""

STATIC_MARGIN = 8e-3
"""[m] a pose on the table whose centre of mass lies at least this far inside its support polygon
is at rest without simulating (:func:`static_margin`). On the 186 start and goal poses of
novel_dev and novel_dev2 every pose the simulation moves by more than 2 mm or 3 deg has a margin
below 4.2 mm; 96 of them are at or above 8 mm."""


@dataclass(frozen=True)
class RestResult:
    """The object alone released at ``pose`` on the table, after it settled."""

    pose: np.ndarray
    """(7,) the pose it was released at (world frame)."""
    settled: np.ndarray
    """(7,) where it came to rest (world frame; the run's xy moved back under ``pose``)."""
    pos_drift: float
    """[m] distance of ``settled`` from ``pose``."""
    rot_drift: float
    """[rad] angle between their orientations."""
    still: bool
    """It came to rest before ``max_time`` (else ``settled`` is where it was then)."""
    sim_time: float
    """[s] simulated (0 when decided statically)."""
    method: str = "simulated"
    """``"simulated"``, or ``"static"``: the centre of mass lies :data:`STATIC_MARGIN` or more
    inside the support polygon, so the object stays (no drift is reported)."""

    def at_rest(self, pos_tol: float = TOL[0], rot_tol: float = TOL[1]) -> bool:
        """It stays within ``pos_tol`` [m] / ``rot_tol`` [rad] of the pose (default: the
        tolerance within which ``execute`` counts the object at its goal)."""
        return self.pos_drift <= pos_tol and self.rot_drift <= rot_tol

    def describe(self) -> str:
        """``"moves 5.5 mm / 11.1 deg"`` (and ``", still moving after 2.0 s"``)."""
        out = f"moves {self.pos_drift * 1e3:.1f} mm / {math.degrees(self.rot_drift):.1f} deg"
        return out if self.still else f"{out}, still moving after {self.sim_time:.1f} s"

    def as_dict(self) -> dict:
        """JSON-serialisable summary (the plans' ``stats["rest"]``)."""
        return {
            "pos_drift_mm": round(self.pos_drift * 1e3, 2),
            "rot_drift_deg": round(math.degrees(self.rot_drift), 2),
            "still": bool(self.still),
            "method": self.method,
            "settled_pose": [float(v) for v in self.settled],
        }


@functools.lru_cache(maxsize=1)
def _scene_options() -> tuple[float, float, int, int, int]:
    """(timestep, impratio, cone, integrator, solver) of the robot scene's MJCF."""
    m = robot.load_model()
    o = m.opt
    return float(o.timestep), float(o.impratio), int(o.cone), int(o.integrator), int(o.solver)


@functools.lru_cache(maxsize=4)
def _model(obj) -> mujoco.MjModel:
    """The object as a free body (its pose is set in ``qpos``) above a table top at z = 0."""
    ts, imp, cone, integ, solver = _scene_options()
    spec = mujoco.MjSpec()
    spec.option.timestep = ts
    spec.option.impratio = imp
    spec.option.cone = cone
    spec.option.integrator = integ
    spec.option.solver = solver
    if _EXEC.noslip_iterations is not None:
        spec.option.noslip_iterations = int(_EXEC.noslip_iterations)
    spec.worldbody.add_geom(  # the scene's table geom (world/scene.py), wide enough to roll on
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[1.0, 1.0, 0.05],
        pos=[0.0, 0.0, -0.05],
        friction=[1.0, 0.005, 0.0001],
    )
    add_object_to_spec(spec, obj, "object", [0, 0, 1, 1, 0, 0, 0], free=True, visual=False)
    return spec.compile()


def _key(obj, rel_pose: np.ndarray, max_time: float, still_time: float, min_time: float) -> str:
    h = hashlib.sha256()
    h.update(f"rest/{VERSION}/{_scene_options()}/{_EXEC.noslip_iterations}".encode())
    for hull in obj.hulls:
        h.update(np.ascontiguousarray(np.asarray(hull.vertices, np.float64)).tobytes())
        h.update(np.ascontiguousarray(np.asarray(hull.faces, np.int64)).tobytes())
    h.update(np.asarray([obj.mass, *np.asarray(obj.com).ravel()], np.float64).tobytes())
    h.update(np.asarray(obj.inertia, np.float64).tobytes())
    h.update((np.round(rel_pose, 9) + 0.0).astype(np.float64).tobytes())  # no -0.0
    h.update(np.asarray([max_time, still_time, min_time], np.float64).tobytes())
    return h.hexdigest()


_MEMO: dict[str, tuple[np.ndarray, bool, float]] = {}


def settle(
    obj,
    pose,
    table_height: float,
    max_time: float = 2.0,
    still_time: float = 0.1,
    min_time: float = 0.3,
    static: bool = True,
) -> RestResult:
    """Release ``obj`` at ``pose`` (7,) at rest on a table top at ``table_height`` and simulate
    until it is still: linear speed below 2 mm/s and angular below 0.02 rad/s for ``still_time``
    [s], after at least ``min_time`` [s]; at most ``max_time`` [s]. Cached (module docstring).
    With ``static``, a pose whose :func:`static_margin` is at least :data:`STATIC_MARGIN` is at
    rest without a simulation (``method == "static"``).
    """
    p = check_pose(pose, "pose")
    if static and static_margin(obj, p, table_height) >= STATIC_MARGIN:
        return RestResult(p, p.copy(), 0.0, 0.0, True, 0.0, method="static")
    r = quat_to_matrix(p[3:] / np.linalg.norm(p[3:]))
    # Yaw and x-y do not change the dynamics: settle at a canonical yaw (the most horizontal
    # body axis along +x; the axes' heights do not depend on yaw) at the origin, turn it back.
    ax = r[:, int(np.argmin(np.abs(r[2])))]
    yaw = float(np.arctan2(ax[1], ax[0]))
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0, 0, 1.0]])
    rel = np.concatenate([[0.0, 0.0, p[2] - table_height], matrix_to_quat(rz.T @ r)])
    key = _key(obj, rel, max_time, still_time, min_time)
    hit = _MEMO.get(key)
    if hit is None:
        path = cache_dir() / "rest" / f"{key}.npz"
        got = read_npz(path, ("settled", "still", "sim_time"), lambda a: a["settled"].shape == (7,))
        if got is not None:
            hit = (got["settled"], bool(got["still"]), float(got["sim_time"]))
        else:
            hit = _simulate(obj, rel, max_time, still_time, min_time)
            write_npz(path, settled=hit[0], still=np.asarray(hit[1]), sim_time=np.asarray(hit[2]))
        _MEMO[key] = hit
    rel_settled, still, sim_time = hit
    rel_settled = np.asarray(rel_settled, float)
    settled = np.concatenate(
        [
            rz @ rel_settled[:3] + [p[0], p[1], table_height],
            matrix_to_quat(rz @ quat_to_matrix(rel_settled[3:])),
        ]
    )
    return RestResult(
        pose=p,
        settled=settled,
        pos_drift=float(np.linalg.norm(settled[:3] - p[:3])),
        rot_drift=float(rotation_angle(quat_to_matrix(p[3:]), quat_to_matrix(settled[3:]))),
        still=still,
        sim_time=sim_time,
    )


def static_margin(obj, pose, table_height: float) -> float:
    """[m] how far inside its support polygon the object's centre of mass lies at ``pose``.

    The support polygon is the convex hull, in x-y, of the collision pieces' vertices within
    :data:`SUPPORT_BAND` of the lowest one (MuJoCo collides the pieces); the margin is the
    distance of the centre of mass's vertical projection from the polygon's nearest edge,
    negative outside. ``-inf`` when the lowest vertex is not on the table top (within the band)
    or the support spans no area (an edge, a point, a rolling side).
    """
    p = np.asarray(pose, float)
    r = quat_to_matrix(p[3:] / np.linalg.norm(p[3:]))
    v = np.concatenate([np.asarray(h.vertices, float) for h in obj.hulls]) @ r.T + p[:3]
    low = float(v[:, 2].min())
    if abs(low - table_height) > SUPPORT_BAND:
        return -math.inf
    base = v[v[:, 2] < low + SUPPORT_BAND, :2]
    try:
        eq = ConvexHull(base).equations  # (F, 3): n . x + d <= 0 inside, |n| = 1
    except (QhullError, ValueError):
        return -math.inf
    c = (r @ np.asarray(obj.com, float) + p[:3])[:2]
    return float(-(eq[:, :2] @ c + eq[:, 2]).max())


def _simulate(obj, rel, max_time, still_time, min_time) -> tuple[np.ndarray, bool, float]:
    m = _model(obj)
    d = mujoco.MjData(m)
    d.qpos[:7] = rel
    mujoco.mj_forward(m, d)
    dt = float(m.opt.timestep)
    need = max(1, int(round(still_time / dt)))
    calm = 0
    for k in range(int(round(max_time / dt))):
        mujoco.mj_step(m, d)
        v = d.qvel[:6]
        calm = calm + 1 if np.linalg.norm(v[:3]) < 2e-3 and np.linalg.norm(v[3:]) < 0.02 else 0
        if calm >= need and (k + 1) * dt >= min_time:
            return d.qpos[:7].copy(), True, (k + 1) * dt
    return d.qpos[:7].copy(), False, float(d.time)
