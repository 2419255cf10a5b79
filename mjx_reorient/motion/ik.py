"""Inverse kinematics of the Panda's tcp: mink (QP, ``daqp``) or a batched damped least squares.

A target is the homogeneous transform ``(4, 4)`` of the ``tcp`` site in the world frame, in [m].
Both solvers start from ``q_init`` and then from deterministic random seeds inside the joint
limits; the fingers are never moved. A result is a success only if an independent
``mj_kinematics`` of the returned configuration puts the tcp site within ``pos_tol`` / ``rot_tol``
of the target, the configuration lies inside the joint limits and ``validity_fn`` (if given)
accepts it: a solver that stalls or clips at a limit is reported as a failure, never as a
silently wrong configuration.

* ``solver="mink"`` steps mink's differential IK (a :class:`mink.FrameTask` on the tcp site, a
  :class:`mink.ConfigurationLimit`, QP solver ``daqp``) one seed at a time. The mink
  ``Configuration`` is built once per model and cached.
* ``solver="dls"`` is a damped-least-squares Newton iteration vectorized over all targets and
  seeds at once (:mod:`~mjx_reorient.motion.ik_dh`): forward kinematics and the geometric
  Jacobian come from Franka's DH table (:mod:`mjx_reorient.world.robot`, which the MJCF is written
  from); joint limits by clipping, and a joint pinned at a limit is taken out of the step so the
  others make up for it. Only the final check uses MuJoCo (a model whose arm differs from the DH
  table gets failures, not wrong answers).
* ``solver="auto"`` (default) uses mink for one target and dls for a batch: on this CPU a mink
  iteration costs less than a dls iteration on one target, while dls on 200 targets at once is
  about 8 times faster per target than mink one by one (``experiments/bench_ik.py``).

A :class:`~mjx_reorient.world.scene.Scene` is solved on the robot-only model: the scene puts the
Panda's base at the world origin, exactly as the robot model does, and the smaller model makes
each iteration cheaper.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from mjx_reorient.errors import InvalidConfig, InvalidPose
from mjx_reorient.geometry import rotation_angle
from mjx_reorient.motion.ik_dh import dls_run
from mjx_reorient.world import robot

__all__ = ["IKConfig", "IKResult", "solve_ik", "solve_ik_batch", "tcp_pose", "SOLVERS"]

SOLVERS = ("auto", "mink", "dls")
"""Names of the available IK solvers."""

LIMIT_TOL = 1e-9
"""Slack in [rad] when checking that a solution lies inside the joint limits."""

_CACHE_SIZE = 8


@dataclass(frozen=True)
class IKConfig:
    """Settings of :func:`solve_ik` and :func:`solve_ik_batch`."""

    n_seeds: int = 8
    """Random restarts tried after ``q_init`` fails (so at most ``1 + n_seeds`` starts)."""
    max_iters: int = 30
    """Iterations per start before giving up on it."""
    pos_tol: float = 1e-3
    """Largest accepted tcp position error in [m]."""
    rot_tol: float = 1e-2
    """Largest accepted tcp orientation error (angle of the relative rotation) in [rad]."""
    dt: float = 1.0
    """Integration step of mink's velocity in [s]; with a unit task gain 1.0 makes each iteration
    a full (damped) Newton step. Unused by ``"dls"``."""
    damping: float = 1e-3
    """Levenberg-Marquardt damping: mink's ``damping`` argument, and ``lambda^2`` added to
    ``J J^T`` in ``"dls"`` (in [m^2] / [rad^2] per unit error)."""
    max_step: float = 0.5
    """``"dls"`` only: largest change of any joint per iteration in [rad]."""
    solver: str = "auto"
    """``"mink"`` (QP with daqp; faster for one target), ``"dls"`` (vectorized damped least
    squares; about 8x faster per target in batches) or ``"auto"``: mink in :func:`solve_ik`,
    dls in :func:`solve_ik_batch`."""
    seed: int = 0
    """Seed of the random restarts; the same seed gives the same restarts for every target."""

    def __post_init__(self):
        if self.solver not in SOLVERS:
            raise InvalidConfig(f"IKConfig.solver: {self.solver!r} not known; valid: {SOLVERS}")
        for name in ("n_seeds",):
            if int(getattr(self, name)) < 0:
                raise InvalidConfig(f"IKConfig.{name} must be >= 0, got {getattr(self, name)}")
        if int(self.max_iters) < 1:
            raise InvalidConfig(f"IKConfig.max_iters must be >= 1, got {self.max_iters}")
        for name in ("pos_tol", "rot_tol", "dt", "max_step"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0:
                raise InvalidConfig(f"IKConfig.{name} must be a positive number, got {v}")
        if not np.isfinite(self.damping) or self.damping < 0:
            raise InvalidConfig(f"IKConfig.damping must be >= 0, got {self.damping}")


@dataclass(frozen=True)
class IKResult:
    """Outcome of one IK query."""

    success: bool
    """True iff ``q`` reaches the target within tolerance, inside the limits, and is valid."""
    q: np.ndarray | None
    """Arm configuration in [rad], shape (7,); None when ``success`` is False."""
    pos_err: float
    """tcp position error in [m] of the best configuration found (of ``q`` on success)."""
    rot_err: float
    """tcp orientation error in [rad] of the best configuration found."""
    iterations: int
    """Solver iterations summed over every start tried."""
    seeds_tried: int
    """Starts tried, ``q_init`` included (1 means ``q_init`` succeeded)."""
    solve_time: float = 0.0
    """Wall time in [s] spent on this query (for a batch: the batch's time divided evenly)."""

    def to_dict(self) -> dict:
        """JSON-ready dict (``q`` as a list or None)."""
        d = asdict(self)
        d["q"] = None if self.q is None else [float(v) for v in self.q]
        return d


# ---------------------------------------------------------------------------------------------
# Per-model context (built once, cached)


class _Context:
    """Name look-ups, a verification MjData and the mink objects of one model."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.arm_qpos = robot.arm_qpos_ids(model)
        jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot.ARM_JOINTS]
        self.arm_dof = np.array([model.jnt_dofadr[j] for j in jids], dtype=int)
        rng = model.jnt_range[jids]
        limited = model.jnt_limited[jids].astype(bool)
        self.lower = np.where(limited, rng[:, 0], -np.pi)
        self.upper = np.where(limited, rng[:, 1], np.pi)
        self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)
        if self.site < 0:
            valid = [model.site(i).name for i in range(model.nsite)]
            raise InvalidConfig(f"site {robot.TCP_SITE!r} not found in the model; sites: {valid}")
        self.q0 = model.qpos0.copy()
        try:
            fq = robot.finger_qpos_ids(model)
            self.q0[fq] = robot.FINGER_MAX
        except InvalidConfig:
            pass
        self.check_data = mujoco.MjData(model)
        self.check_data.qpos[:] = self.q0
        base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "link0")
        mujoco.mj_kinematics(model, self.check_data)
        self.base = np.eye(4)
        if base >= 0:
            self.base[:3, :3] = self.check_data.xmat[base].reshape(3, 3)
            self.base[:3, 3] = self.check_data.xpos[base]
        self.base_inv = np.linalg.inv(self.base)
        self._mink = None

    def mink_objects(self):
        if self._mink is None:
            from mjx_reorient.lazy import import_mink

            mink = import_mink()

            conf = mink.Configuration(self.model, self.q0.copy())
            task = mink.FrameTask(
                robot.TCP_SITE, "site", position_cost=1.0, orientation_cost=1.0, gain=1.0
            )
            limits = [mink.ConfigurationLimit(self.model)]
            self._mink = (mink, conf, task, limits)
        return self._mink

    def fk(self, q: np.ndarray) -> np.ndarray:
        """tcp transform (4, 4) of arm configuration ``q`` by ``mj_kinematics``."""
        d = self.check_data
        d.qpos[:] = self.q0
        d.qpos[self.arm_qpos] = q
        mujoco.mj_kinematics(self.model, d)
        t = np.eye(4)
        t[:3, :3] = d.site_xmat[self.site].reshape(3, 3)
        t[:3, 3] = d.site_xpos[self.site]
        return t


_CONTEXTS: OrderedDict[int, _Context] = OrderedDict()
_ROBOT_MODEL: list[mujoco.MjModel] = []


def _robot_model() -> mujoco.MjModel:
    if not _ROBOT_MODEL:
        _ROBOT_MODEL.append(robot.load_model())
    return _ROBOT_MODEL[0]


def _context(model_or_scene) -> _Context:
    if isinstance(model_or_scene, mujoco.MjModel):
        model = model_or_scene
    elif hasattr(model_or_scene, "model") and hasattr(model_or_scene, "arm_qpos"):
        model = _robot_model()  # a Scene: base at the origin, as in the robot model
    else:
        raise InvalidConfig(
            f"expected an mujoco.MjModel or a Scene, got {type(model_or_scene).__name__}"
        )
    key = id(model)
    ctx = _CONTEXTS.get(key)
    if ctx is None or ctx.model is not model:
        ctx = _Context(model)
        _CONTEXTS[key] = ctx
        while len(_CONTEXTS) > _CACHE_SIZE:
            _CONTEXTS.popitem(last=False)
    _CONTEXTS.move_to_end(key)
    return ctx


def tcp_pose(model_or_scene, q: np.ndarray) -> np.ndarray:
    """tcp transform in the world of arm configuration ``q`` (7,) by ``mj_kinematics``, (4, 4)."""
    ctx = _context(model_or_scene)
    return ctx.fk(_check_q(q, "q"))


# ---------------------------------------------------------------------------------------------
# Input checks


def _check_q(q, name: str) -> np.ndarray:
    try:
        arr = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        raise InvalidConfig(f"{name}: expected 7 joint angles in [rad], got {q!r}") from None
    if arr.shape != (7,) or not np.all(np.isfinite(arr)):
        raise InvalidConfig(f"{name}: expected 7 finite joint angles in [rad], got {arr.tolist()}")
    return arr


def _check_q_init(q_init, n: int) -> np.ndarray:
    """(n, 7) starts from ``q_init`` of shape (7,) (shared) or (n, 7); InvalidConfig otherwise."""
    qi = np.asarray(q_init, dtype=float)
    if qi.shape == (7,):
        qi = np.broadcast_to(qi, (n, 7))
    if qi.shape != (n, 7) or not np.all(np.isfinite(qi)):
        raise InvalidConfig(
            f"q_init: expected shape (7,) or ({n}, 7) of finite values, got {qi.shape}"
        )
    return qi


def _check_targets(targets) -> np.ndarray:
    try:
        t = np.asarray(targets, dtype=float)
    except (TypeError, ValueError):
        raise InvalidPose(f"IK target: expected (4, 4) transforms, got {targets!r}") from None
    if t.ndim < 2 or t.shape[-2:] != (4, 4):
        raise InvalidPose(f"IK target: expected shape (4, 4) or (B, 4, 4), got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InvalidPose("IK target: contains NaN or infinite values")
    r = t[..., :3, :3]
    ortho = np.abs(np.einsum("...ji,...jk->...ik", r, r) - np.eye(3)).max(axis=(-2, -1))
    det = np.linalg.det(r)
    if (
        np.any(ortho > 1e-6)
        or np.any(det < 0)
        or np.any(np.abs(t[..., 3, :] - [0, 0, 0, 1]) > 1e-9)
    ):
        raise InvalidPose(
            "IK target: not a rigid transform (rotation must be orthonormal with det +1, "
            "last row [0, 0, 0, 1])"
        )
    return t


# ---------------------------------------------------------------------------------------------
# Errors and verification


def _errors(t: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position [m] and rotation [rad] errors of transforms (..., 4, 4) against targets."""
    pos = np.linalg.norm(t[..., :3, 3] - target[..., :3, 3], axis=-1)
    rot = rotation_angle(t[..., :3, :3], target[..., :3, :3])
    return pos, rot


def _verify(ctx: _Context, q: np.ndarray, target: np.ndarray, cfg: IKConfig, validity_fn):
    """Independent check of a candidate: (ok, pos_err, rot_err)."""
    pos, rot = _errors(ctx.fk(q), target)
    inside = bool(np.all(q >= ctx.lower - LIMIT_TOL) and np.all(q <= ctx.upper + LIMIT_TOL))
    ok = bool(pos <= cfg.pos_tol and rot <= cfg.rot_tol and inside)
    if ok and validity_fn is not None:
        ok = bool(validity_fn(q.copy()))
    return ok, float(pos), float(rot)


@functools.lru_cache(maxsize=64)
def _seeds(seed: int, n: int, lower: bytes, upper: bytes) -> np.ndarray:
    """The ``n`` uniform random seeds (n, 7) of ``seed`` within the limits (read-only, cached:
    every solve of one configuration draws the same ones)."""
    rng = np.random.default_rng(seed)
    out = rng.uniform(np.frombuffer(lower), np.frombuffer(upper), size=(n, 7))
    out.flags.writeable = False
    return out


def _starts(ctx: _Context, q_init: np.ndarray, cfg: IKConfig) -> np.ndarray:
    """``q_init`` (clipped into the limits) followed by ``n_seeds`` uniform seeds, (1 + S, 7)."""
    lo, hi = np.asarray(ctx.lower, float), np.asarray(ctx.upper, float)
    seeds = _seeds(cfg.seed, int(cfg.n_seeds), lo.tobytes(), hi.tobytes())
    return np.concatenate([np.clip(q_init, ctx.lower, ctx.upper)[None], seeds])


# ---------------------------------------------------------------------------------------------
# mink


def _mink_run(ctx: _Context, q0: np.ndarray, target: np.ndarray, cfg: IKConfig):
    """One start of mink's IK; returns (q (7,), iterations)."""
    mink, conf, task, limits = ctx.mink_objects()
    full = ctx.q0.copy()
    full[ctx.arm_qpos] = q0
    conf.update(full)
    task.set_target(mink.SE3.from_matrix(target))
    # Stop a little inside the tolerance: mink's error is a log-map, the check is FK.
    ptol, rtol = 0.5 * cfg.pos_tol, 0.5 * cfg.rot_tol
    it = 0
    for it in range(1, cfg.max_iters + 1):
        err = task.compute_error(conf)
        if np.linalg.norm(err[:3]) < ptol and np.linalg.norm(err[3:]) < rtol:
            it -= 1
            break
        try:
            v = mink.solve_ik(
                conf, [task], cfg.dt, solver="daqp", damping=cfg.damping, limits=limits
            )
        except mink.MinkError:  # e.g. an infeasible QP at a limit: this start is over
            break
        v[np.setdiff1d(np.arange(ctx.model.nv), ctx.arm_dof)] = 0.0  # fingers etc. stay put
        conf.integrate_inplace(v, cfg.dt)
    q = np.clip(conf.q[ctx.arm_qpos].copy(), ctx.lower, ctx.upper)
    return q, it


# ---------------------------------------------------------------------------------------------
# Public API


def solve_ik(
    model_or_scene,
    target_tcp: np.ndarray,
    q_init: np.ndarray | None = None,
    config: IKConfig | None = None,
    validity_fn: Callable[[np.ndarray], bool] | None = None,
) -> IKResult:
    """Arm configuration that puts the tcp site at ``target_tcp``.

    Args:
        model_or_scene: an ``MjModel`` with the Panda's joints and ``tcp`` site, or a
            :class:`~mjx_reorient.world.scene.Scene` (solved on the robot-only model).
        target_tcp: tcp transform in the world, shape (4, 4), [m].
        q_init: first start in [rad], shape (7,); default :data:`robot.HOME_Q`. Clipped into the
            joint limits.
        config: solver settings; default :class:`IKConfig()`.
        validity_fn: optional predicate on a solution (7,) -> bool, e.g. a collision check; a
            solution it rejects counts as a failed start and the next seed is tried.

    Returns:
        An :class:`IKResult`; ``success`` is False (and ``q`` None) if no start converged to a
        verified, valid configuration.

    Raises:
        InvalidPose: ``target_tcp`` is not a finite rigid transform.
        InvalidConfig: ``q_init`` is not 7 finite numbers, or the model lacks the Panda.
    """
    cfg = config or IKConfig()
    target = _check_targets(target_tcp)
    if target.shape != (4, 4):
        raise InvalidPose(
            f"IK target: expected shape (4, 4), got {target.shape}; see solve_ik_batch"
        )
    if cfg.solver == "dls":
        return solve_ik_batch(model_or_scene, target[None], q_init, cfg, validity_fn)[0]
    if cfg.solver == "auto":
        cfg = dataclasses.replace(cfg, solver="mink")
    t0 = time.perf_counter()
    ctx = _context(model_or_scene)
    q_init = robot.HOME_Q if q_init is None else _check_q(q_init, "q_init")
    best = (np.inf, np.inf)
    total = 0
    for k, start in enumerate(_starts(ctx, q_init, cfg)):
        q, it = _mink_run(ctx, start, target, cfg)
        total += it
        ok, pos, rot = _verify(ctx, q, target, cfg, validity_fn)
        if ok:
            return IKResult(True, q, pos, rot, total, k + 1, time.perf_counter() - t0)
        if pos + rot < sum(best):
            best = (pos, rot)
    return IKResult(False, None, best[0], best[1], total, cfg.n_seeds + 1, time.perf_counter() - t0)


def solve_ik_batch(
    model_or_scene,
    targets: np.ndarray,
    q_init: np.ndarray | None = None,
    config: IKConfig | None = None,
    validity_fn: Callable[[np.ndarray], bool] | None = None,
) -> list[IKResult]:
    """:func:`solve_ik` for many targets; ``"dls"`` runs them as one vectorized batch.

    With ``"dls"`` every target's ``q_init`` runs in one batch, then every seed of every target
    still unsolved in a second; seeds are verified in order, so each result equals a single
    :func:`solve_ik` call on that target. ``"mink"`` solves the targets one after another.

    Args:
        model_or_scene: as in :func:`solve_ik`.
        targets: tcp transforms in the world, shape (B, 4, 4), [m].
        q_init: first start, shape (7,) shared or (B, 7); default :data:`robot.HOME_Q`.
        config: solver settings.
        validity_fn: as in :func:`solve_ik`.

    Returns:
        B results, in the order of ``targets``.
    """
    cfg = config or IKConfig()
    tg = _check_targets(targets)
    if tg.ndim != 3:
        raise InvalidPose(f"IK targets: expected shape (B, 4, 4), got {tg.shape}")
    b = tg.shape[0]
    if q_init is None:
        q_init = robot.HOME_Q
    qi = _check_q_init(q_init, b)
    if cfg.solver == "mink":
        return [solve_ik(model_or_scene, tg[i], qi[i], cfg, validity_fn) for i in range(b)]
    cfg = dataclasses.replace(cfg, solver="dls")
    t0 = time.perf_counter()
    ctx = _context(model_or_scene)
    starts = np.stack([_starts(ctx, qi[i], cfg) for i in range(b)])  # (B, 1 + S, 7)
    solved = np.zeros(b, dtype=bool)
    q_out: list[np.ndarray | None] = [None] * b
    err = np.full((b, 2), np.inf)
    iters = np.zeros(b, dtype=int)
    tried = np.zeros(b, dtype=int)
    # Round 1: q_init of every target. Round 2: every seed of every target still unsolved, in one
    # batch; the seeds are then verified in order, so the outcome (and the counts) are those of
    # trying them one after another.
    rounds = [np.arange(1)]
    if cfg.n_seeds:
        rounds.append(np.arange(1, cfg.n_seeds + 1))
    for ks in rounds:
        idx = np.flatnonzero(~solved)
        if idx.size == 0:
            break
        q0 = starts[idx][:, ks].reshape(-1, 7)
        q, it = dls_run(ctx, q0, np.repeat(tg[idx], len(ks), axis=0), cfg)
        q, it = q.reshape(idx.size, len(ks), 7), it.reshape(idx.size, len(ks))
        for row, i in enumerate(idx):
            for j in range(len(ks)):
                iters[i] += it[row, j]
                tried[i] += 1
                ok, pos, rot = _verify(ctx, q[row, j], tg[i], cfg, validity_fn)
                if ok:
                    solved[i], q_out[i] = True, q[row, j]
                    err[i] = (pos, rot)
                    break
                if pos + rot < err[i].sum():
                    err[i] = (pos, rot)
    per = (time.perf_counter() - t0) / max(b, 1)
    return [
        IKResult(
            bool(solved[i]),
            q_out[i],
            float(err[i, 0]),
            float(err[i, 1]),
            int(iters[i]),
            int(tried[i]),
            per,
        )
        for i in range(b)
    ]
