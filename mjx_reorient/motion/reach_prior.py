"""A cheap reachability prior for the grasp selection (issue 15).

:meth:`~.grasp_filter.PoseFilter.select` walks grasps best first by quality and runs collision-free
IK on each until it has ``k``; a grasp the arm cannot reach costs a full damped-least-squares run
with restarts. A prior predicts from the tcp pose alone (world = robot base frame) which grasps
will pass, and the walk tries the predicted-reachable ones first (quality order within each
group). It only reorders: every grasp chosen still has its own collision-free IK.

* :class:`HandClearance`: whether the open hand at a grasp keeps the IK validity check's padding
  from the object. The IK of the grasp table checks the arm with the fingers fully open and
  counts every pair closer than the padding, while the grasps are generated free of the object
  by a far smaller margin; a grasp whose palm or fingers come within the padding of the object
  fails IK at every pose (the hand's place relative to the object is the grasp's). Object frame,
  once per grasp (MuJoCo collision of the free hand, tens of microseconds).
* :func:`geometric_score`: the reach margin of the wrist centre (the tcp moved back along its
  approach axis by the hand's length) from the shoulder (joint 2, 0.333 m above the base),
  against the arm's stretched length and a folded minimum; > 0 predicts reachable.
* :func:`wrist_margin`: the wrist centre (link 6 lies about it) clear of the table and of the
  clutter's bounding boxes; on novel_dev most IK failures of clear grasps are link 6 against a
  clutter box or the table.

``"geometric"`` = clear, within reach and the wrist free.
* :class:`LogisticPrior` (``"learned"``): a logistic regression on :func:`learned_features`, weights a small ``.npz``
  file (``models/reach_prior.npz``; trained by ``experiments/reach_prior.py fit`` on the solver's
  own IK outcomes of sampled problems), numpy only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mjx_reorient.errors import InvalidConfig

__all__ = [
    "features",
    "geometric_score",
    "logistic",
    "LogisticPrior",
    "HandClearance",
    "predict",
    "PRIORS",
]

SHOULDER = np.array([0.0, 0.0, 0.333])
"""Joint 2 of the Panda in the base frame [m]."""
HAND_LENGTH = 0.107 + 0.1034
"""Flange to tcp plus the last link's flange offset [m]: the wrist centre lies this far back."""
REACH_MAX = 0.72
"""Shoulder to wrist with the elbow stretched [m] (0.316 and 0.384 m links, 0.0825 m offsets)."""
REACH_MIN = 0.20
"""Shoulder to wrist below which the elbow cannot fold [m]."""
WRIST_TABLE = 0.04
"""Least height [m] of the wrist centre above the table (link 6 around it)."""
WRIST_CLUTTER = 0.05
"""Least distance [m] of the wrist centre from a clutter item's (grown) bounding box."""
PRIORS = ("none", "geometric", "learned")
DEFAULT_WEIGHTS = Path(__file__).resolve().parents[2] / "models" / "reach_prior.npz"


class HandClearance:
    """Per object grasp (object frame tcp), memoised: True where the hand with the fingers at
    ``opening`` keeps ``padding`` from the object (see the module docstring)."""

    def __init__(self, obj, tcp: np.ndarray, padding: float, opening: float):
        from mjx_reorient.motion.hand import HandChecker

        self.tcp = np.asarray(tcp, float)
        self.opening = float(opening)
        self.checker = HandChecker(obj, None, margin=0.0, object_margin=float(padding))
        self.known = np.full(len(self.tcp), -1, dtype=np.int8)

    def __call__(self, rows: np.ndarray) -> np.ndarray:
        rows = np.asarray(rows, dtype=int)
        todo = rows[self.known[rows] < 0]
        if todo.size:
            hit = self.checker.collides(self.tcp[todo], self.opening)
            self.known[todo] = ~hit
        return self.known[rows] > 0


def _wrist(tcp: np.ndarray) -> np.ndarray:
    return tcp[:, :3, 3] - HAND_LENGTH * tcp[:, :3, 2]


def geometric_score(tcp: np.ndarray) -> np.ndarray:
    """(N,) reach margin [m] of the wrist centre of tcp transforms ``tcp`` (N, 4, 4)."""
    r = np.linalg.norm(_wrist(np.asarray(tcp, float)) - SHOULDER, axis=1)
    return np.minimum(REACH_MAX - r, r - REACH_MIN)


def wrist_margin(tcp: np.ndarray, table_height: float, boxes: np.ndarray) -> np.ndarray:
    """(N,) clearance margin [m] of the wrist centre (link 6 sits around it): its height above
    the table less :data:`WRIST_TABLE`, its distance from the nearest clutter box (K, 2, 3)
    less :data:`WRIST_CLUTTER`, whichever is smaller; > 0 predicts the wrist is free."""
    w = _wrist(np.asarray(tcp, float))
    m = w[:, 2] - float(table_height) - WRIST_TABLE
    for lo, hi in np.asarray(boxes, float).reshape(-1, 2, 3):
        d = np.linalg.norm(np.maximum(0.0, np.maximum(lo - w, w - hi)), axis=1)
        m = np.minimum(m, d - WRIST_CLUTTER)
    return m


def features(tcp: np.ndarray) -> np.ndarray:
    """(N, 18) features of tcp transforms (N, 4, 4) in the base frame: the tcp and wrist
    positions, their distances from the shoulder (and squares), the horizontal radius, the
    approach and closing axes, the approach along the radial direction, the azimuth."""
    t = np.asarray(tcp, float)
    p, a, b = t[:, :3, 3], t[:, :3, 2], t[:, :3, 0]
    w = _wrist(t)
    rs = np.linalg.norm(p - SHOULDER, axis=1)
    rw = np.linalg.norm(w - SHOULDER, axis=1)
    rho = np.linalg.norm(p[:, :2], axis=1)
    u = p[:, :2] / np.maximum(rho, 1e-9)[:, None]
    a_rad = np.einsum("ni,ni->n", a[:, :2], u)
    phi = np.arctan2(p[:, 1], p[:, 0])
    return np.column_stack(
        [
            p,
            w[:, 2],
            rs,
            rw,
            rs**2,
            rw**2,
            rho,
            a,
            np.abs(b[:, 2]),
            a_rad,
            a_rad * rw,
            np.cos(phi),
            np.abs(np.sin(phi)),
            a[:, 2] * rw,
        ]
    )


def learned_features(tcp: np.ndarray, clear: np.ndarray, wrist: np.ndarray) -> np.ndarray:
    """:func:`features` with the hand clearance flag, the reach margin and the wrist margin
    (:func:`wrist_margin`, clipped to 0.1 m) and its sign."""
    wr = np.minimum(np.asarray(wrist, float), 0.1)
    return np.column_stack(
        [features(tcp), np.asarray(clear, float), geometric_score(tcp), wr, wr > 0]
    )


def logistic(x: np.ndarray, w: dict) -> np.ndarray:
    """(N,) P(reachable) of features ``x`` under weights ``w`` (mean, std, coef, bias)."""
    z = ((x - w["mean"]) / w["std"]) @ w["coef"] + float(w["bias"])
    return 1.0 / (1.0 + np.exp(-np.clip(z, -30, 30)))


class LogisticPrior:
    """P(reachable) of tcp transforms from a weights file (see the module docstring)."""

    def __init__(self, path: str | Path = DEFAULT_WEIGHTS):
        path = Path(path)
        if not path.is_file():
            raise InvalidConfig(f"reach prior weights not found: {path}")
        with np.load(path) as d:
            self.w = {k: np.asarray(d[k], float) for k in ("mean", "std", "coef", "bias")}
        if self.w["coef"].shape != (learned_features(np.eye(4)[None], [1], [0.1]).shape[1],):
            raise InvalidConfig(f"reach prior weights {path}: wrong feature count")

    def __call__(self, tcp: np.ndarray, clear: np.ndarray, wrist: np.ndarray) -> np.ndarray:
        return logistic(learned_features(tcp, clear, wrist), self.w)


_LOADED: dict = {}


def predict(kind: str, tcp: np.ndarray, clear: np.ndarray, wrist: np.ndarray) -> np.ndarray:
    """(N,) bool predicted reachable by prior ``kind`` of :data:`PRIORS` for world (= base
    frame) tcp transforms ``tcp`` (N, 4, 4) whose hand clearance (:class:`HandClearance`) is
    ``clear`` (N,) and wrist margin (:func:`wrist_margin`) ``wrist`` (N,): ``"geometric"``
    clear, within reach and the wrist free; ``"learned"`` P >= 0.5."""
    if kind not in PRIORS or kind == "none":
        raise InvalidConfig(f"reach prior must be 'geometric' or 'learned', got {kind!r}")
    if kind == "geometric":
        return np.asarray(clear, bool) & (geometric_score(tcp) > 0) & (np.asarray(wrist) > 0)
    if kind not in _LOADED:
        _LOADED[kind] = LogisticPrior()
    return _LOADED[kind](tcp, clear, wrist) >= 0.5
