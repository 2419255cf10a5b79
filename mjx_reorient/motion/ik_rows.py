"""Many IK rows as arrays: :func:`~mjx_reorient.motion.ik.solve_ik_batch`'s ``"dls"`` without
restarts, verified in one vectorized pass instead of one ``mj_kinematics`` per row.

:func:`solve_dls_rows` gives, for every row, what ``solve_ik_batch(model, targets, q_init,
IKConfig(solver="dls", n_seeds=0, ...))`` gives: the same damped-least-squares run
(``ik_dh.dls_run`` on the same starts), and ``ok`` equal to that result's ``success``. Only the
verification differs in how it is computed: ``solve_ik_batch`` builds an :class:`IKResult` per
row after an independent ``mj_kinematics`` of it (about 20 µs a row in Python); here the tcp of
every row comes from Franka's DH chain at once (``ik_dh.dh_chain``, the table the MJCF is written
from) and only rows whose position or rotation error lies within :data:`MARGIN` of a tolerance
are verified by ``mj_kinematics`` as before. The DH chain is checked once per model against
``mj_kinematics`` at fixed configurations; a model whose arm differs from the table by more than
:data:`AGREE` is verified row by row (the same answers, at the old cost). The errors of the two
forward kinematics differ by round-off (below 1e-12 m and rad on the Panda model), far below
:data:`MARGIN`, so the decisions are those of ``mj_kinematics``.

The scene PCE's features (``batch.segment_features``) solve their IK through this, at training
and at solve time alike.
"""

from __future__ import annotations

import numpy as np

from mjx_reorient.errors import InvalidConfig, InvalidPose
from mjx_reorient.motion import ik, ik_dh
from mjx_reorient.world import robot

__all__ = ["solve_dls_rows", "walk_lines", "MARGIN", "AGREE"]

MARGIN = 1e-9
"""Rows whose DH-chain error is this close [m or rad] to ``pos_tol`` or ``rot_tol`` are
verified by ``mj_kinematics`` (the DH chain and MuJoCo agree to round-off, ~1e-15 m)."""

AGREE = 1e-12
"""Largest difference [m, or per rotation-matrix entry] between the DH chain and
``mj_kinematics`` at the check configurations for the vectorized verification to be used."""

_AGREES: dict[int, tuple[object, bool]] = {}


def _dh_agrees(ctx) -> bool:
    """Whether the DH chain reproduces ``ctx``'s ``mj_kinematics`` (checked once per model)."""
    hit = _AGREES.get(id(ctx.model))
    if hit is not None and hit[0] is ctx.model:
        return hit[1]
    rng = np.random.default_rng(0)
    q = rng.uniform(ctx.lower, ctx.upper, size=(32, 7))
    dh = ctx.base @ ik_dh.dh_chain(q)[0]
    mj = np.stack([ctx.fk(x) for x in q])
    ok = bool(np.abs(dh - mj).max() <= AGREE)
    _AGREES[id(ctx.model)] = (ctx.model, ok)
    return ok


def _verified(ctx, q: np.ndarray, targets: np.ndarray, cfg: ik.IKConfig) -> np.ndarray:
    """``ik._verify(ctx, q[i], targets[i], cfg, None)[0]`` of every row, (N,) bool."""
    n = len(q)
    inside = np.all((q >= ctx.lower - ik.LIMIT_TOL) & (q <= ctx.upper + ik.LIMIT_TOL), axis=1)
    if n == 0:
        return inside
    if _dh_agrees(ctx):
        pos, rot = ik._errors(ctx.base @ ik_dh.dh_chain(q)[0], targets)
        ok = (pos <= cfg.pos_tol) & (rot <= cfg.rot_tol) & inside
        near = (np.abs(pos - cfg.pos_tol) <= MARGIN) | (np.abs(rot - cfg.rot_tol) <= MARGIN)
        near |= ~np.isfinite(pos) | ~np.isfinite(rot)
    else:
        ok = np.zeros(n, bool)
        near = np.ones(n, bool)
    for i in np.flatnonzero(near):
        ok[i] = ik._verify(ctx, q[i], targets[i], cfg, None)[0]
    return ok


# ---------------------------------------------------------------------------------------------
# The DLS iteration of ik_dh.dls_run with fewer numpy calls per iteration


def _scan_template():
    """Per joint ``RotX(alpha) TransX(a) RotZ(q) TransZ(d)`` at q = 0 with its rotation's first two
    columns zeroed (filled per q from the cos and sin factors below), and the tool; (8, 4, 4)."""
    m = np.zeros((8, 4, 4))
    m[:7] = ik_dh.DH_FIXED
    m[:7, :3, 3] = ik_dh.DH_FIXED[:, :3, 3] + robot.DH_D[:, None] * ik_dh.DH_FIXED[:, :3, 2]
    m[:7, :3, :2] = 0.0
    m[7] = ik_dh.DH_TOOL
    ca, sa = ik_dh.DH_FIXED[:, 1, 1], ik_dh.DH_FIXED[:, 2, 1]
    c, s = np.zeros((7, 3, 2)), np.zeros((7, 3, 2))
    c[:, 0, 0], c[:, 1, 1], c[:, 2, 1] = 1.0, ca, sa
    s[:, 0, 1], s[:, 1, 0], s[:, 2, 0] = -1.0, ca, sa
    return m, c, s


_SCAN_M, _SCAN_C, _SCAN_S = _scan_template()
_C1, _C2 = np.array([1, 2, 0]), np.array([2, 0, 1])  # cross product components
_C1, _C2 = np.array([1, 2, 0]), np.array([2, 0, 1])  # cross product components
_SCAN_MAX = 128  # rows up to which the prefix-product chain is the cheaper one on this CPU


def _chain_scan(q: np.ndarray):
    """``ik_dh.dh_chain`` as prefix products of the 8 joint and tool transforms (three batched
    matmuls, Hillis-Steele): few numpy calls, for few rows. Returns tcp (N, 3, 4), joint axes
    (N, 7, 3) and points on them (N, 7, 3), base frame."""
    m = np.empty((len(q), 8, 4, 4))
    m[:] = _SCAN_M
    m[:, :7, :3, :2] = np.cos(q)[..., None, None] * _SCAN_C + np.sin(q)[..., None, None] * _SCAN_S
    for k in (1, 2, 4):
        m[:, k:] = m[:, :-k] @ m[:, k:]
    return m[:, 7, :3], m[:, :7, :3, 2], m[:, :7, :3, 3]


def _chain_columns(q: np.ndarray):
    """``ik_dh.dh_chain`` column by column ((N, 3) arrays; RotX(+-pi/2) as a swap of columns):
    cheap per row, for many rows. Same returns as :func:`_chain_scan`."""
    n = len(q)
    c, s = np.cos(q), np.sin(q)
    x, y, z = (np.zeros((n, 3)) for _ in range(3))
    x[:, 0], y[:, 1], z[:, 2] = 1.0, 1.0, 1.0
    p = np.zeros((n, 3))
    axes, points = np.empty((n, 7, 3)), np.empty((n, 7, 3))
    for i in range(7):
        if robot.DH_A[i]:
            p = p + robot.DH_A[i] * x
        if robot.DH_ALPHA[i] > 0.1:  # +pi/2: y' = z, z' = -y (cos(pi/2) ~ 6e-17 dropped)
            y, z = z, -y
        elif robot.DH_ALPHA[i] < -0.1:
            y, z = -z, y
        axes[:, i] = z
        ci, si = c[:, i, None], s[:, i, None]
        x, y = ci * x + si * y, ci * y - si * x
        if robot.DH_D[i]:
            p = p + robot.DH_D[i] * z
        points[:, i] = p
    tool = ik_dh.DH_TOOL
    t = np.empty((n, 3, 4))
    t[:, :, 0] = tool[0, 0] * x + tool[1, 0] * y
    t[:, :, 1] = tool[0, 1] * x + tool[1, 1] * y
    t[:, :, 2] = z
    t[:, :, 3] = p + tool[2, 3] * z
    return t, axes, points


_R1, _R2 = (np.array([2, 0, 1]), np.array([1, 2, 0])), (np.array([1, 2, 0]), np.array([2, 0, 1]))


def _rotvec(r: np.ndarray) -> np.ndarray:
    """``ik_dh.rotvec`` (the same operations) without its ``errstate`` context per call."""
    ang = np.arccos(np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    v = r[:, _R1[0], _R1[1]] - r[:, _R2[0], _R2[1]]
    scale = np.full(len(r), 0.5)
    np.divide(ang, 2.0 * np.sin(ang), out=scale, where=ang >= 1e-6)
    out = scale[:, None] * v
    near_pi = ang > np.pi - 1e-3
    if np.any(near_pi):
        out[near_pi] = ik_dh.rotvec(r[near_pi])
    return out


def _dls_run(ctx, q0: np.ndarray, targets: np.ndarray, cfg: ik.IKConfig):
    """``ik_dh.dls_run``: the same damped-least-squares steps and stops (a row stops once within
    half the tolerances or after ``max_iters`` steps; a joint pinned at a limit and pushed
    further is taken out of its step; steps capped at ``max_step``, clipped into the limits),
    computed with about half the numpy calls per iteration (every active row has taken the same
    number of steps, so no per-row counters; arrays are compacted only when a row stops). The
    results agree with ``ik_dh.dls_run``'s to round-off (about 1e-12 rad on rows that converge).
    Returns (N, 7) final configurations and (N,) steps taken."""
    tgt = ctx.base_inv @ targets
    q = np.array(q0, float)
    n = len(q)
    iters = np.zeros(n, dtype=int)
    idx = np.arange(n)
    qa, tp, tr = q.copy(), tgt[:, :3, 3], tgt[:, :3, :3]
    ptol, rtol = 0.5 * cfg.pos_tol, 0.5 * cfg.rot_tol
    lam = cfg.damping * np.eye(6)
    lo, hi = ctx.lower, ctx.upper
    lo_pin, hi_pin = lo + 1e-6, hi - 1e-6
    chain = _chain_scan if n <= _SCAN_MAX else _chain_columns
    for it in range(cfg.max_iters + 1):
        t, axes, points = chain(qa)
        e = np.empty((len(qa), 6))
        e[:, :3] = tp - t[:, :, 3]
        e[:, 3:] = _rotvec(tr @ np.swapaxes(t[:, :, :3], 1, 2))
        sq = e * e  # np.linalg.norm's sums
        done = (np.sqrt(np.add.reduce(sq[:, :3], axis=1)) < ptol) & (
            np.sqrt(np.add.reduce(sq[:, 3:], axis=1)) < rtol
        )
        if it == cfg.max_iters:
            done[:] = True
        if done.any():
            q[idx[done]] = qa[done]
            iters[idx[done]] = it
            keep = ~done
            if not keep.any():
                break
            idx, qa, tp, tr, e = idx[keep], qa[keep], tp[keep], tr[keep], e[keep]
            t, axes, points = t[keep], axes[keep], points[keep]
        d = t[:, None, :, 3] - points  # the Jacobian's rows: axis x (tcp - point), axis
        jt = np.empty((len(qa), 7, 6))
        jt[..., :3] = axes[..., _C1] * d[..., _C2] - axes[..., _C2] * d[..., _C1]  # np.cross's
        jt[..., 3:] = axes
        jac = np.swapaxes(jt, 1, 2)
        dq = ik_dh.dls_step(jac, e, lam)
        pinned = ((qa <= lo_pin) & (dq < 0)) | ((qa >= hi_pin) & (dq > 0))
        rows = np.flatnonzero(pinned.any(axis=1))
        if rows.size:
            dq[rows] = ik_dh.dls_step(jac[rows] * ~pinned[rows, None, :], e[rows], lam)
        scale = np.maximum(1.0, np.abs(dq).max(axis=1) / cfg.max_step)
        qa = np.minimum(np.maximum(qa + dq / scale[:, None], lo), hi)  # np.clip's
    return q, iters


def solve_dls_rows(
    model_or_scene, targets: np.ndarray, q_init: np.ndarray, config: ik.IKConfig | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Damped-least-squares IK of every row from its own start, no restarts.

    Args:
        model_or_scene: as in :func:`~mjx_reorient.motion.ik.solve_ik`.
        targets: (N, 4, 4) tcp transforms in the world [m].
        q_init: (N, 7) starts [rad] (clipped into the joint limits), or (7,) shared.
        config: solver settings; ``n_seeds`` must be 0 (no restarts), ``solver`` is taken as
            ``"dls"``.

    Returns:
        ``(q, ok)``: (N, 7) the final configurations of the DLS run (a failed row's too) and
        (N,) bool, each equal to ``solve_ik_batch``'s ``success`` of that row (whose ``q`` is
        ``q[i]`` when it succeeds).

    Raises:
        InvalidPose: targets that are not finite rigid transforms of shape (N, 4, 4).
        InvalidConfig: ``q_init`` of a wrong shape or not finite; ``n_seeds`` not 0.
    """
    cfg = config or ik.IKConfig(n_seeds=0)
    if cfg.n_seeds != 0:
        raise InvalidConfig(f"solve_dls_rows: IKConfig.n_seeds must be 0, got {cfg.n_seeds}")
    tg = ik._check_targets(targets)
    if tg.ndim != 3:
        raise InvalidPose(f"IK targets: expected shape (N, 4, 4), got {tg.shape}")
    n = tg.shape[0]
    qi = ik._check_q_init(q_init, n)
    ctx = ik._context(model_or_scene)
    if n == 0:
        return np.zeros((0, 7)), np.zeros(0, bool)
    q0 = np.clip(qi, ctx.lower, ctx.upper)
    q, _ = _dls_run(ctx, q0, tg, cfg)
    return q, _verified(ctx, q, tg, cfg)


def walk_lines(
    model_or_scene,
    q0: np.ndarray,
    t_from: np.ndarray,
    to: np.ndarray,
    margin0: np.ndarray,
    steps: int,
    max_jump: float,
    config: ik.IKConfig | None = None,
) -> np.ndarray:
    """IK along straight tcp lines: ``t_from`` (M, 4, 4) -> positions ``to`` (M, 3) at ``steps``
    waypoints (``t_from``'s rotation), from ``q0`` (M, 7), each waypoint seeded by the previous.

    Returns (M, 3): ``ok`` (every waypoint solved and no joint jump above ``max_jump`` [rad]),
    the largest joint jump and the lowest joint-limit margin (as a fraction of the range; from
    ``margin0``, the margin at ``q0``). Waypoint k of a row is solved from the configuration
    its waypoint k - 1 left; a failed waypoint leaves it unchanged (``good`` falls, no jump, the
    same margin). So once a waypoint fails, the next ones start from the same configuration until one succeeds: they
    are solved together in one DLS run (the first success among them counts, the rest is
    dropped), which gives every row what waypoint-by-waypoint solving gives, in fewer
    sequential runs (a line that fails throughout takes 2 runs, not 8)."""
    span = robot.JOINT_UPPER - robot.JOINT_LOWER
    m = len(q0)
    q, mar = q0.copy(), margin0.copy()
    good, jmp = np.ones(m, bool), np.zeros(m)
    k = np.ones(m, int)  # the next waypoint
    stale = np.zeros(m, bool)  # the last waypoint failed: q is where it started
    while True:
        live = np.flatnonzero(k <= steps)
        if not len(live):
            break
        fresh, st = live[~stale[live]], live[stale[live]]
        n_st = steps + 1 - k[st]
        job_row = np.concatenate([fresh, np.repeat(st, n_st)])
        job_wp = np.concatenate([k[fresh], *[np.arange(k[r], steps + 1) for r in st]])
        tgt = t_from[job_row].copy()
        tgt[:, :3, 3] += (to[job_row] - t_from[job_row, :3, 3]) * (job_wp / steps)[:, None]
        qs, ok = solve_dls_rows(model_or_scene, tgt, q[job_row], config)
        f_ok = ok[: len(fresh)]
        win = np.concatenate([fresh[f_ok], np.zeros(0, int)])
        qw = qs[: len(fresh)][f_ok]
        k[fresh] += 1
        good[fresh[~f_ok]] = False
        stale[fresh] = ~f_ok
        at = len(fresh)
        for r, c in zip(st, n_st, strict=True):  # the first success of each stale row
            hit = np.flatnonzero(ok[at : at + c])
            if len(hit):
                win = np.append(win, r)
                qw = np.concatenate([qw, qs[at + hit[0]][None]])
                k[r] += hit[0] + 1
                stale[r] = False
            else:
                k[r] = steps + 1
            at += c
        if len(win):
            jmp[win] = np.maximum(jmp[win], np.linalg.norm(qw - q[win], axis=1))
            mar[win] = np.minimum(
                mar[win], (np.minimum(qw - robot.JOINT_LOWER, robot.JOINT_UPPER - qw) / span).min(1)
            )
            q[win] = qw
    return np.stack([(good & (jmp <= max_jump)).astype(float), jmp, mar], axis=1)
