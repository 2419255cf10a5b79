"""Grasp-aware reorientation candidates, chains of them, and the verdict when there is no plan.

The paper's candidate set (:func:`~mjx_reorient.world.placements.candidate_set`: ``m`` stable
placements x ``n`` yaws at the start's x-y) ignores the grasps: on real meshes one problem in six
has no candidate sharing a grasp with both the start and the goal (issue 17). Here the candidates
are chosen from the grasps instead:

1. *Orientations* (bases): every hull face the object rests on, unmerged
   (:func:`~mjx_reorient.world.placements.resting_orientations`: a lying bottle rests at each
   roll), the start's and the goal's own orientations, and the faces nearest to the rotations
   between start and goal (slerp, yaw aligned), for objects that roll.
2. *Which grasps a base admits*: the hand tests against the table (approach direction, tcp
   height, hand boxes above the table top) depend only on the tilt of the object, not on its yaw
   or its x-y, so each base is tested once (:meth:`PoseFilter.free` with the object far from the
   clutter): ``T_b``, a superset of the grasps usable at any pose of that base.
3. *Bridges*: bases sharing grasps with the start's mask ``S`` and with the goal's ``G``
   (``|S & T_b| > 0`` and ``|T_b & G| > 0``), ranked by the smaller count.
4. *Chains*: when no base bridges, the graph with the bases as nodes and shared grasps as edges
   (``S - T_a - T_b - G`` ...) gives the chains of 2..``max_depth`` intermediate poses, shortest
   first, then by their narrowest edge.
5. *Poses*: each chosen base is placed at the start's x-y, at the goal's x-y and at free spots of
   the table (clear of the clutter's bounding boxes, within the arm's comfortable reach), at the
   yaw (of ``n_yaws``) where its shared grasps point best for the arm (the per-pose quality of
   :func:`~mjx_reorient.motion.prefilter.pose_factor`, the tcp within reach).

Rows left over are filled with the paper's candidates. The :class:`Verdict` names why no plan can
exist when the test of step 2 proves it (no grasp at an end, no chain of up to ``max_depth``
intermediate poses among the bases), which differs from a budget that ran out.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from mjx_reorient.deadline import check
from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import matrix_to_pose, pose_to_matrix
from mjx_reorient.motion.prefilter import pose_factor
from mjx_reorient.search import chain_proof, long_chains
from mjx_reorient.search.verdicts import Verdict
from mjx_reorient.world.placements import resting_height, resting_orientations

__all__ = [
    "CandidateConfig",
    "GraspCandidates",
    "grasp_candidates",
]

FAR = 1.0e3
"""x [m] the object is moved to for the table-only hand test (far from every clutter item)."""


@dataclass(frozen=True)
class CandidateConfig:
    """Settings of the grasp-aware candidate set."""

    n_candidates: int = 30
    """Candidate rows besides the goal (the paper's ``m * n`` = 30)."""
    n_yaws: int = 12
    """Rotations about the vertical tried per base and position."""
    max_bases: int = 24
    """Most probable resting faces kept as bases (those near the start-goal rotations, the
    start's and the goal's own orientation are added)."""
    n_slerp: int = 7
    """Rotations between start and goal (yaw aligned) whose nearest resting face is a base."""
    n_spots: int = 2
    """Free spots of the table (besides the start's and goal's x-y) a base is placed at."""
    reach: tuple[float, float] = (0.3, 0.72)
    """Horizontal distance [m] from the robot base within which a spot or a tcp counts as
    comfortably reachable."""
    clearance: float = 0.02
    """Gap [m] kept between a candidate's footprint and a clutter item's bounding box."""
    max_chains: int = 8
    """Chains of two or more intermediate poses turned into candidate tuples."""

    def __post_init__(self):
        for name in ("n_candidates", "n_yaws", "max_bases", "n_spots", "max_chains"):
            if getattr(self, name) < 1:
                raise InvalidConfig(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.reach[0] < self.reach[1]:
            raise InvalidConfig(f"reach must be 0 <= lo < hi, got {self.reach}")


@dataclass
class GraspCandidates:
    """The grasp-aware candidate set of one problem.

    Attributes:
        poses: (N, 7) candidate poses (the goal is not among them).
        kind: (N,) ``"bridge"`` (shares grasps with start and goal), ``"chain"`` (a node of a
            chain), ``"paper"`` (fill from the paper's set).
        n_start, n_goal: (N,) grasps the pose's base shares with the start / the goal by the
            table test (an upper bound of the real count).
        chains: candidate row tuples of chains of 2..max_depth intermediate poses, best first.
        n_bases: orientations considered.
        verdict: set when the table test proves there is no plan (:class:`Verdict`), else None.
        time_s: [s] spent building the set.
    """

    poses: np.ndarray
    kind: list[str]
    n_start: np.ndarray
    n_goal: np.ndarray
    chains: list[tuple[int, ...]] = field(default_factory=list)
    n_bases: int = 0
    n_bridges: int = 0
    verdict: Verdict | None = None
    time_s: float = 0.0


# ------------------------------------------------------------------------------------- bases


def _yaw(angle: float) -> np.ndarray:
    return Rotation.from_euler("z", angle).as_matrix()


def _bases(obj, start_r, goal_r, table_h, cfg: CandidateConfig) -> tuple[np.ndarray, np.ndarray]:
    """(B, 3, 3) base rotations and (B,) heights: start, goal, resting faces (near the start-goal
    path first, then by probability); deduplicated by downward normal."""
    faces = resting_orientations(obj, table_h)
    fn = faces.normals / np.linalg.norm(faces.normals, axis=1, keepdims=True)
    # Yaw-align the goal to the start, then snap rotations between them to the nearest face.
    yaws = np.linspace(0.0, 2.0 * np.pi, 72, endpoint=False)
    ang = [
        np.linalg.norm(Rotation.from_matrix(_yaw(a) @ goal_r @ start_r.T).as_rotvec()) for a in yaws
    ]
    g_al = _yaw(yaws[int(np.argmin(ang))]) @ goal_r
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([start_r, g_al])))
    path = slerp(np.linspace(0.0, 1.0, cfg.n_slerp + 2)[1:-1]).as_matrix()
    near = [int(np.argmax(fn @ -r[2])) for r in path]
    order = list(dict.fromkeys([*near, *range(min(cfg.max_bases, len(faces)))]))
    rots = [start_r, goal_r, *faces.rotations[order]]
    out_r, out_n = [], []
    for r in rots:
        n = -r[2]
        if any(n @ m > np.cos(np.deg2rad(2.0)) for m in out_n):
            continue
        out_r.append(r)
        out_n.append(n)
    heights = np.array([resting_height(obj, r, table_h) for r in out_r])
    return np.asarray(out_r), heights


def _table_masks(table, rots, heights, rows=None, deadline=None) -> np.ndarray:
    """(B, G) grasps free of the table (hand test with no clutter near) at each base; with
    ``rows``, only those grasps are tested (the others are False). Raises
    :class:`~mjx_reorient.deadline.OutOfTime` before a base once ``deadline`` has passed."""
    g = len(table.grasps.width)
    out = np.zeros((len(rots), g), bool)
    filt, usable = table.filter, table.usable
    if rows is not None:  # the same filter on a subset of the grasps (its arrays are per grasp)
        rows = np.asarray(rows, int)
        filt = copy.copy(filt)
        filt.grasps = table.grasps.take(rows)
        usable = usable[rows]
    for i, (r, h) in enumerate(zip(rots, heights, strict=True)):
        check(deadline)  # one base's hand filter is the unit of work
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = r, [FAR, 0.0, h]
        m = filt.free(matrix_to_pose(t))[0] & usable
        if rows is None:
            out[i] = m
        else:
            out[i, rows] = m
    return out


# ------------------------------------------------------------------------------------- poses


def _clutter_xy(problem, margin: float) -> np.ndarray:
    """(K, 2, 2) xy bounding boxes of the clutter grown by ``margin``."""
    out = []
    for c in problem.clutter:
        v = np.concatenate([np.asarray(h, float).reshape(-1, 3) for h in c.hull_vertices()])
        out.append([v[:, :2].min(0) - margin, v[:, :2].max(0) + margin])
    return np.asarray(out, float).reshape(-1, 2, 2)


def _spots(problem, radius: float, cfg: CandidateConfig, boxes) -> list[np.ndarray]:
    """Free table spots (x, y): the one nearest the start-goal midpoint, then the most clear."""
    tb = problem.table
    c, h = np.asarray(tb.center, float), np.asarray(tb.half_size, float) - radius
    xs = np.arange(c[0] - h[0], c[0] + h[0] + 1e-9, 0.04)
    ys = np.arange(c[1] - h[1], c[1] + h[1] + 1e-9, 0.04)
    grid = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    r = np.linalg.norm(grid, axis=1)
    grid = grid[(r >= cfg.reach[0] + radius) & (r <= cfg.reach[1] - radius)]
    ends = np.stack([problem.start_pose[:2], problem.goal_pose[:2]])
    grid = grid[np.linalg.norm(grid[:, None] - ends[None], axis=2).min(1) > 2.0 * radius]
    if len(boxes):
        d = np.maximum(boxes[None, :, 0] - grid[:, None], grid[:, None] - boxes[None, :, 1])
        gap = np.linalg.norm(np.maximum(d, 0.0), axis=2).min(1)
        grid, gap = grid[gap > radius], gap[gap > radius]
    else:
        gap = np.full(len(grid), 1.0)
    if not len(grid):
        return []
    mid = ends.mean(0)
    out = [grid[int(np.argmin(np.linalg.norm(grid - mid, axis=1)))]]
    while len(out) < cfg.n_spots:
        far = np.linalg.norm(grid[:, None] - np.asarray(out)[None], axis=2).min(1) > 0.15
        if not far.any():
            break
        score = np.where(far, np.minimum(gap, 0.2), -1.0)
        out.append(grid[int(np.argmax(score))])
    return out


def _place(problem, table, rot, h, sides, positions, cfg, boxes) -> list[tuple[float, np.ndarray]]:
    """Best yaw of base ``rot`` at each position, by how well the grasps of each side (lists of
    grasp rows) point for the arm there: [(score, pose)] per position where it fits."""
    obj = problem.obj
    tcp = np.asarray(table.grasps.tcp)
    qual = np.asarray(table.grasps.quality)
    yaws = np.arange(cfg.n_yaws) * 2.0 * np.pi / cfg.n_yaws
    rz = np.stack([_yaw(a) for a in yaws])  # (Y, 3, 3)
    rr = rz @ rot  # (Y, 3, 3) object -> world rotations
    foot = np.einsum("yij,pj->ypi", rr[:, :2], obj.support)  # (Y, P, 2) before translation
    local = []
    for rows in sides:  # keep the best 64 of each side by quality (the score takes the top 5)
        rows = np.asarray(rows, int)
        rows = rows[np.argsort(-qual[rows], kind="stable")[:64]]
        local.append((rows, rot @ tcp[rows, :3, :3], tcp[rows, :3, 3] @ rot.T))
    out = []
    tb = problem.table
    for xy in positions:
        pts = foot + np.asarray(xy)[None, None]  # (Y, P, 2)
        lo, hi = pts.min(1), pts.max(1)  # (Y, 2)
        fits = np.all(tb.contains_xy(pts, 0.01), axis=1)
        if len(boxes):
            hit = np.all((lo[:, None] <= boxes[None, :, 1]) & (hi[:, None] >= boxes[None, :, 0]), 2)
            fits &= ~hit.any(1)
        if not fits.any():
            continue
        score = np.full(len(yaws), np.inf)
        for rows, r_loc, p_loc in local:
            n_r = len(rows)
            w = np.zeros((len(yaws), n_r, 4, 4))
            w[..., :3, :3] = np.einsum("yij,rjk->yrik", rz, r_loc)
            w[..., :3, 3] = np.einsum("rj,yij->yri", p_loc, rz) + [xy[0], xy[1], h]
            w[..., 3, 3] = 1.0
            rad = np.linalg.norm(w[..., :2, 3], axis=2)
            ok = (rad >= cfg.reach[0] - 0.1) & (rad <= cfg.reach[1] + 0.1)
            f = pose_factor(w.reshape(-1, 4, 4)).reshape(len(yaws), n_r)
            v = -np.sort(-(qual[rows][None] * f * ok), axis=1)[:, :5]
            score = np.minimum(score, v.mean(1) if n_r else 0.0)
        score = np.where(fits, score, -1.0)
        y = int(np.argmax(score))
        if score[y] > 0:
            t = np.eye(4)
            t[:3, :3], t[:3, 3] = rr[y], [xy[0], xy[1], h]
            out.append((float(score[y]), matrix_to_pose(t)))
    return out


# --------------------------------------------------------------------------------- candidates


def _chains(ns, ng, share, max_depth: int, limit: int) -> list[tuple[tuple[int, ...], int]]:
    """Base paths ``(b_1 .. b_d)``, d = 2..max_depth, whose every edge shares a grasp, shortest
    first, then by their narrowest edge (widest first): [(path, narrowest count)]."""
    for depth in range(2, max_depth + 1):
        found = long_chains.paths(ns, ng, share, depth, limit, cap=None)
        if found:
            return found  # the shortest chains that exist
    return []


def grasp_candidates(
    problem,
    table,
    goal_key,
    paper: np.ndarray,
    config: CandidateConfig | None = None,
    max_depth: int = 2,
    long_depth: int = 0,
    deadline: float | None = None,
) -> GraspCandidates:
    """The grasp-aware candidates of ``problem`` (module docstring).

    Args:
        problem: the problem.
        table: its :class:`~mjx_reorient.motion.grasp_table.GraspTable` (masks of the start,
            key ``"start"``, and of the goal, key ``goal_key``, are registered with it).
        goal_key: the goal's mask key in ``table``.
        paper: (P, 7) the paper's candidates (goal excluded), used to fill the rows.
        config: settings.
        max_depth: most intermediate poses of a chain.
        long_depth: when no chain of at most ``max_depth`` poses exists through the set's own
            bases, the shortest chains through every resting orientation of the hull, up to
            this many poses (:func:`~mjx_reorient.search.long_chains.longer`; 0: none longer).
        deadline: ``time.perf_counter()`` value after which no base's masks are computed
            (:class:`~mjx_reorient.deadline.OutOfTime` is raised; None: none).
    """
    t0 = time.perf_counter()
    cfg = config or CandidateConfig()
    obj, tb = problem.obj, problem.table
    n = cfg.n_candidates
    s_mask = table.mask("start", problem.start_pose)
    g_mask = table.mask(goal_key, problem.goal_pose)
    start_r = pose_to_matrix(problem.start_pose)[:3, :3]
    goal_r = pose_to_matrix(problem.goal_pose)[:3, :3]

    def done(poses, kind, ns, ng, chains=(), n_bases=0, n_br=0, verdict=None):
        poses, kind = list(poses), list(kind)
        ns, ng = list(ns), list(ng)
        have = np.asarray(poses, float).reshape(-1, 7)
        for p in paper:
            if len(poses) >= n:
                break
            if not len(have) or np.abs(have - p).max(1).min() > 1e-9:
                poses.append(p)
                kind.append("paper")
                ns.append(0)
                ng.append(0)
        return GraspCandidates(
            poses=np.asarray(poses, float).reshape(-1, 7),
            kind=kind,
            n_start=np.asarray(ns, int),
            n_goal=np.asarray(ng, int),
            chains=list(chains),
            n_bases=n_bases,
            n_bridges=n_br,
            verdict=verdict,
            time_s=time.perf_counter() - t0,
        )

    if not s_mask.any() or not g_mask.any():
        end = "start" if not s_mask.any() else "goal"
        v = Verdict(
            f"no_grasp_at_{end}",
            f"no grasp of the object ({len(table.grasps.width)} checked) has a free hand at the "
            f"{end} pose: impossible for this hand",
        )
        return done([], [], [], [], verdict=v)
    rots, heights = _bases(obj, start_r, goal_r, tb.height, cfg)
    ends = np.flatnonzero(s_mask | g_mask)
    t_sg = _table_masks(table, rots, heights, ends, deadline)
    ns = (t_sg & s_mask).sum(1)
    ng = (t_sg & g_mask).sum(1)
    bridge = np.flatnonzero((ns > 0) & (ng > 0))
    bridge = bridge[np.argsort(-np.minimum(ns[bridge], ng[bridge]), kind="stable")]

    support = obj.support - obj.com
    radius = float(np.linalg.norm(support[:, :2], axis=1).max()) + cfg.clearance
    boxes = _clutter_xy(problem, cfg.clearance)
    positions = [
        problem.start_pose[:2],
        problem.goal_pose[:2],
        *_spots(problem, radius, cfg, boxes),
    ]

    per_base: list[list[tuple[float, np.ndarray]]] = []
    for b in bridge:
        sides = [np.flatnonzero(t_sg[b] & s_mask), np.flatnonzero(t_sg[b] & g_mask)]
        per_base.append(
            sorted(
                _place(problem, table, rots[b], heights[b], sides, positions, cfg, boxes),
                key=lambda sp: -sp[0],
            )
        )
    poses, kind, cs, cg = [], [], [], []
    for j in range(len(positions)):  # round robin: every bridge's best pose, then the next ...
        for b, placed in zip(bridge, per_base, strict=True):
            if j < len(placed) and len(poses) < n:
                poses.append(placed[j][1])
                kind.append("bridge")
                cs.append(ns[b])
                cg.append(ng[b])

    chains: list[tuple[int, ...]] = []
    verdict = None
    if max_depth >= 2 and (len(poses) == 0 or len(bridge) == 0):
        full = _table_masks(table, rots, heights, deadline=deadline)
        nsf, ngf = (full & s_mask).sum(1), (full & g_mask).sum(1)
        fi = full.astype(np.float32)
        share = (fi @ fi.T).astype(int)
        np.fill_diagonal(share, 0)
        paths = _chains(nsf, ngf, share, max_depth, cfg.max_chains)
        masks_of = lambda r, h: _table_masks(table, r, h, deadline=deadline)  # noqa: E731
        if not paths and len(bridge) == 0:  # every resting orientation, chains up to long_depth
            rots, heights, full, paths = long_chains.longer(
                obj, tb.height, masks_of, (rots, heights, full), s_mask, g_mask, max_depth,
                long_depth, cfg.max_chains,
            )  # fmt: skip
            nsf, ngf = (full & s_mask).sum(1), (full & g_mask).sum(1)
        row_of: dict[int, int] = {}
        for path, _ in paths:
            rows = []
            for i, b in enumerate(path):
                if b not in row_of:
                    prev = s_mask if i == 0 else full[path[i - 1]]
                    nxt = g_mask if i == len(path) - 1 else full[path[i + 1]]
                    sides = [np.flatnonzero(full[b] & prev), np.flatnonzero(full[b] & nxt)]
                    placed = _place(
                        problem, table, rots[b], heights[b], sides, positions, cfg, boxes
                    )
                    if not placed or len(poses) >= n:
                        break
                    row_of[b] = len(poses)
                    poses.append(max(placed, key=lambda sp: sp[0])[1])
                    kind.append("chain")
                    cs.append(nsf[b])
                    cg.append(ngf[b])
                rows.append(row_of[b])
            else:
                chains.append(tuple(rows))
        if not paths and len(bridge) == 0:
            v = chain_proof.no_chain(
                obj,
                tb.height,
                masks_of,
                len(table.grasps.width),
                (rots, heights, full),
                s_mask,
                g_mask,
                max(max_depth, long_depth),
            )
            verdict = Verdict(*v) if v else None
    elif len(bridge) == 0 and max_depth < 2:
        verdict = Verdict(
            "no_chain",
            f"no single intermediate pose shares grasps with start and goal ({len(rots)} resting "
            "orientations, any yaw and position)",
        )
    return done(poses, kind, cs, cg, chains, len(rots), len(bridge), verdict)
