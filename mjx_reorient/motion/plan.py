"""Plan files (`mjx_reorient.plan/1`) and their kinematic check against the problem's scene.

A *plan* is what a solver hands to execution: a sequence of steps that moves the Panda from the
problem's ``robot_q``, picks the object, places it at each reorientation pose in turn and finally
at the goal pose. Steps are

* ``move``: a joint-space path ``q`` of shape (N, 7) in [rad] that the arm follows by straight
  lines between consecutive waypoints, with ``holding`` saying whether the object is carried;
* ``grasp``: close the fingers on the object; ``width`` [m] is the gap between the finger pads
  when they touch it (each finger at ``width / 2``);
* ``release``: open the fingers (to ``width`` [m] if given, else fully), leaving the object on the
  table.

The JSON file (``PLAN.json``) names the problem (``PLAN.problem.json``) and a self-contained MJCF
of the scene (``PLAN.scene.xml``), both written beside it by :func:`save_plan` and stored as paths
relative to the plan file::

    {"format": "mjx_reorient.plan/1", "status": "solved" | "no_solution", "reason": "...",
     "problem": "PLAN.problem.json", "scene": "PLAN.scene.xml",
     "arm_joints": ["joint1", ..., "joint7"], "finger_joints": ["finger_joint1", "finger_joint2"],
     "start_pose": [7], "goal_pose": [7], "reorientation_poses": [[7], ...],
     "steps": [{"kind": "move", "holding": false, "q": [[7], ...]}, {"kind": "grasp", "width": w},
               {"kind": "move", "holding": true, "q": [...]}, {"kind": "release"}, ...],
     "cost": 131.0, "time_s": 2.1, "first_solution_s": 0.4, "anytime": [[t_s, cost], ...],
     "solver": "es", "stats": {...}}

:func:`check_plan` replays a plan kinematically (MuJoCo ``mj_kinematics`` + ``mj_collision``, no
dynamics) and lists every rule it breaks; see its docstring for the rules and tolerances.
"""

from __future__ import annotations

import json
import math
import numbers
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from mjx_reorient.errors import InvalidPlan, ReorientError
from mjx_reorient.geometry import (
    invert,
    matrix_to_pose,
    pose_to_matrix,
    quat_to_matrix,
    rotation_angle,
)
from mjx_reorient.jsonio import read_json
from mjx_reorient.motion.costs import path_cost, plan_metric
from mjx_reorient.world import placements, robot
from mjx_reorient.world.problem import Problem, load_problem, save_problem

__all__ = [
    "FORMAT",
    "STEP_KINDS",
    "STATUSES",
    "Step",
    "Plan",
    "CheckConfig",
    "CheckReport",
    "save_plan",
    "load_plan",
    "plan_paths",
    "check_plan",
    "pose_error",
]

FORMAT = "mjx_reorient.plan/1"
STEP_KINDS = ("move", "grasp", "release")
"""The kinds of plan steps."""
STATUSES = ("solved", "no_solution")
"""The values of a plan's ``status``."""

_REQUIRED = (
    "format",
    "status",
    "problem",
    "arm_joints",
    "finger_joints",
    "start_pose",
    "goal_pose",
    "reorientation_poses",
    "steps",
)
_OPTIONAL = ("reason", "scene", "cost", "time_s", "first_solution_s", "anytime", "solver", "stats")


def _fail(msg: str) -> InvalidPlan:
    return InvalidPlan(" ".join(str(msg).split()))


def _array(value, shape: tuple, what: str) -> np.ndarray:
    """``value`` as a finite float array of ``shape`` (-1 = any length), else InvalidPlan."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise _fail(
            f"{what}: expected numbers of shape {_shape_str(shape)}, got {_short(value)}"
        ) from None
    ok = a.ndim == len(shape) and all(
        s == -1 or s == n for s, n in zip(shape, a.shape, strict=False)
    )
    if not ok:
        raise _fail(f"{what}: expected shape {_shape_str(shape)}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise _fail(f"{what}: contains NaN or infinite values")
    return a


def _shape_str(shape: tuple) -> str:
    return (
        "("
        + ", ".join("N" if s == -1 else str(s) for s in shape)
        + ("," if len(shape) == 1 else "")
        + ")"
    )


def _short(value) -> str:
    s = repr(value)
    return s if len(s) <= 60 else s[:57] + "..."


def _number(value, what: str, optional: bool = False) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise _fail(f"{what}: expected a number, got {_short(value)}")
    if not math.isfinite(value):
        raise _fail(f"{what}: must be finite, got {value}")
    return float(value)


def _pose(value, what: str) -> np.ndarray:
    p = _array(value, (7,), what)
    n = float(np.linalg.norm(p[3:]))
    if abs(n - 1.0) > 1e-3:
        raise _fail(f"{what}: quaternion norm is {n:.6f}, expected 1 (w-first unit quaternion)")
    p = p.copy()
    p[3:] /= n
    return p


@dataclass(frozen=True, eq=False)
class Step:
    """One step of a plan. Build with :meth:`move`, :meth:`grasp` or :meth:`release`."""

    kind: str
    """``"move"``, ``"grasp"`` or ``"release"``."""
    holding: bool = False
    """For a move: whether the object is carried (it then moves rigidly with the ``tcp`` site)."""
    q: np.ndarray | None = None
    """For a move: arm waypoints in [rad], shape (N, 7), N >= 1; None for other kinds."""
    width: float | None = None
    """Grasp: gap between the finger pads in [m] when they touch the object (required).
    Release: opening in [m] the fingers go to (None = fully open, :data:`robot.MAX_OPENING`)."""

    def __post_init__(self):
        if self.kind not in STEP_KINDS:
            raise _fail(f"step kind {self.kind!r} is unknown; valid kinds: {list(STEP_KINDS)}")
        if self.kind == "move":
            if self.q is None:
                raise _fail("a move step needs waypoints q of shape (N, 7)")
            q = _array(self.q, (-1, 7), "move q")
            if len(q) == 0:
                raise _fail("move q: needs at least one waypoint")
            object.__setattr__(self, "q", q)
            object.__setattr__(self, "holding", bool(self.holding))
            if self.width is not None:
                raise _fail("a move step has no width")
        else:
            if self.q is not None:
                raise _fail(f"a {self.kind} step has no waypoints q")
            if self.kind == "grasp" and self.width is None:
                raise _fail("a grasp step needs a width [m]")
            if self.width is not None:
                object.__setattr__(self, "width", _number(self.width, f"{self.kind} width"))

    @classmethod
    def move(cls, q, holding: bool = False) -> Step:
        """A move along waypoints ``q`` (N, 7) [rad], carrying the object if ``holding``."""
        return cls("move", holding=holding, q=q)

    @classmethod
    def grasp(cls, width: float) -> Step:
        """Close the fingers on the object; ``width`` [m] is the pad gap at contact."""
        return cls("grasp", width=width)

    @classmethod
    def release(cls, width: float | None = None) -> Step:
        """Open the fingers to ``width`` [m] (None: fully open)."""
        return cls("release", width=width)

    def to_dict(self) -> dict:
        """The step as its JSON dict."""
        if self.kind == "move":
            return {"kind": "move", "holding": self.holding, "q": self.q.tolist()}
        d: dict = {"kind": self.kind}
        if self.width is not None:
            d["width"] = self.width
        return d

    @classmethod
    def from_dict(cls, data, index: int = 0) -> Step:
        """Parse one step dict; raises InvalidPlan naming ``steps[index]``."""
        what = f"steps[{index}]"
        if not isinstance(data, dict):
            raise _fail(f'{what}: expected an object with a "kind", got {_short(data)}')
        kind = data.get("kind")
        if kind not in STEP_KINDS:
            raise _fail(f"{what}: unknown step kind {kind!r}; valid kinds: {list(STEP_KINDS)}")
        allowed = {
            "move": {"kind", "holding", "q"},
            "grasp": {"kind", "width"},
            "release": {"kind", "width"},
        }[kind]
        extra = sorted(set(data) - allowed)
        if extra:
            raise _fail(
                f"{what} ({kind}): unknown field(s) {extra}; valid fields: {sorted(allowed)}"
            )
        try:
            if kind == "move":
                if "q" not in data:
                    raise _fail('missing field "q"')
                holding = data.get("holding", False)
                if not isinstance(holding, bool):
                    raise _fail(f"holding: expected true or false, got {_short(holding)}")
                return cls.move(data["q"], holding)
            if kind == "grasp":
                if "width" not in data:
                    raise _fail('missing field "width"')
                return cls.grasp(_number(data["width"], "width"))
            return cls.release(_number(data.get("width"), "width", optional=True))
        except InvalidPlan as e:
            raise _fail(f"{what} ({kind}): {e}") from None


@dataclass(frozen=True, eq=False)
class Plan:
    """A solver's answer to a problem; see the module docstring for the file format.

    Poses are ``[x, y, z, qw, qx, qy, qz]`` in the world frame, [m].
    """

    status: str
    """``"solved"`` or ``"no_solution"``."""
    start_pose: np.ndarray
    """The object's start pose, shape (7,) (a copy of the problem's)."""
    goal_pose: np.ndarray
    """The object's goal pose, shape (7,) (a copy of the problem's)."""
    steps: tuple[Step, ...] = ()
    """The steps, in order; empty for ``no_solution``."""
    reorientation_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    """Intermediate placements, in order, shape (K, 7); each release puts the object at the next
    of these, the last release at the goal."""
    reason: str = ""
    """Why there is no solution (required for ``no_solution``)."""
    cost: float | None = None
    """The paper's plan metric (:func:`mjx_reorient.motion.costs.plan_metric`), as the solver computed it."""
    time_s: float | None = None
    """Wall-clock planning time in [s]."""
    first_solution_s: float | None = None
    """Wall-clock time in [s] to the first solution found."""
    anytime: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """The anytime curve: rows ``[t_s, cost]`` of each improvement, shape (M, 2)."""
    solver: str = ""
    """Name of the solver (``"es"``, ``"esce"``, ``"ours"``, ...)."""
    stats: dict = field(default_factory=dict)
    """Solver-specific statistics (JSON-serialisable)."""
    arm_joints: tuple[str, ...] = robot.ARM_JOINTS
    """Joint names of the 7 columns of every ``q``."""
    finger_joints: tuple[str, ...] = robot.FINGER_JOINTS
    """The finger joints that ``width`` drives (each at ``width / 2``)."""
    problem_file: str | None = None
    """Path of the problem file relative to the plan file (set by save/load)."""
    scene_file: str | None = None
    """Path of the scene MJCF relative to the plan file (set by save/load)."""

    def __post_init__(self):
        if self.status not in STATUSES:
            raise _fail(f"status: {self.status!r} is unknown; valid: {list(STATUSES)}")
        object.__setattr__(self, "start_pose", _pose(self.start_pose, "start_pose"))
        object.__setattr__(self, "goal_pose", _pose(self.goal_pose, "goal_pose"))
        rp = (
            np.asarray(self.reorientation_poses, dtype=float).reshape(-1, 7)
            if len(self.reorientation_poses)
            else np.zeros((0, 7))
        )
        rp = (
            np.stack([_pose(p, f"reorientation_poses[{i}]") for i, p in enumerate(rp)])
            if len(rp)
            else rp
        )
        object.__setattr__(self, "reorientation_poses", rp)
        an = np.asarray(self.anytime, dtype=float) if len(self.anytime) else np.zeros((0, 2))
        object.__setattr__(self, "anytime", _array(an, (-1, 2), "anytime"))
        steps = tuple(self.steps)
        for i, s in enumerate(steps):
            if not isinstance(s, Step):
                raise _fail(f"steps[{i}]: expected a Step, got {type(s).__name__}")
        object.__setattr__(self, "steps", steps)
        object.__setattr__(self, "arm_joints", tuple(self.arm_joints))
        object.__setattr__(self, "finger_joints", tuple(self.finger_joints))
        if self.arm_joints != robot.ARM_JOINTS:
            raise _fail(
                f"arm_joints: expected {list(robot.ARM_JOINTS)}, got {list(self.arm_joints)}"
            )
        if self.finger_joints != robot.FINGER_JOINTS:
            raise _fail(
                f"finger_joints: expected {list(robot.FINGER_JOINTS)}, got {list(self.finger_joints)}"
            )
        for name in ("cost", "time_s", "first_solution_s"):
            object.__setattr__(self, name, _number(getattr(self, name), name, optional=True))
        if not isinstance(self.stats, dict):
            raise _fail(f"stats: expected an object, got {_short(self.stats)}")

    @property
    def moves(self) -> list[Step]:
        """The move steps, in order."""
        return [s for s in self.steps if s.kind == "move"]

    def to_dict(self) -> dict:
        """The JSON-ready dict of this plan (``problem``/``scene`` as stored in the plan)."""
        d: dict = {"format": FORMAT, "status": self.status}
        if self.status == "no_solution" or self.reason:
            d["reason"] = self.reason
        d["problem"] = self.problem_file
        d["scene"] = self.scene_file
        d["arm_joints"] = list(self.arm_joints)
        d["finger_joints"] = list(self.finger_joints)
        d["start_pose"] = self.start_pose.tolist()
        d["goal_pose"] = self.goal_pose.tolist()
        d["reorientation_poses"] = self.reorientation_poses.tolist()
        d["steps"] = [s.to_dict() for s in self.steps]
        d["cost"] = self.cost
        d["time_s"] = self.time_s
        d["first_solution_s"] = self.first_solution_s
        d["anytime"] = self.anytime.tolist()
        d["solver"] = self.solver
        d["stats"] = self.stats
        return d

    @classmethod
    def from_dict(cls, data) -> Plan:
        """Parse and validate a plan dict.

        Raises:
            InvalidPlan: one line naming the first problem (format, missing or unknown field,
                shape, NaN, unknown step kind).
        """
        if not isinstance(data, dict):
            raise _fail("plan: the top level must be a JSON object")
        if data.get("format") != FORMAT:
            raise _fail(f'plan: "format" must be "{FORMAT}", got {data.get("format")!r}')
        missing = [k for k in _REQUIRED if k not in data]
        if missing:
            raise _fail(f"plan: missing required field(s) {missing}")
        extra = sorted(set(data) - set(_REQUIRED) - set(_OPTIONAL))
        if extra:
            raise _fail(
                f"plan: unknown field(s) {extra}; valid fields: {sorted(_REQUIRED + _OPTIONAL)}"
            )
        status = data["status"]
        if status not in STATUSES:
            raise _fail(f"plan: status {status!r} is unknown; valid: {list(STATUSES)}")
        reason = data.get("reason", "")
        if not isinstance(reason, str):
            raise _fail(f"plan: reason must be a string, got {_short(reason)}")
        if status == "no_solution" and not reason.strip():
            raise _fail('plan: a no_solution plan needs a non-empty "reason"')
        for key in ("problem", "scene"):
            v = data.get(key)
            if v is not None and not isinstance(v, str):
                raise _fail(f'plan: "{key}" must be a relative path string, got {_short(v)}')
        for key in ("arm_joints", "finger_joints"):
            if not isinstance(data[key], list) or not all(isinstance(n, str) for n in data[key]):
                raise _fail(f'plan: "{key}" must be a list of joint names, got {_short(data[key])}')
        rp = data["reorientation_poses"]
        if not isinstance(rp, list):
            raise _fail(f"plan: reorientation_poses must be a list of poses, got {_short(rp)}")
        rposes = [_pose(p, f"reorientation_poses[{i}]") for i, p in enumerate(rp)]
        if not isinstance(data["steps"], list):
            raise _fail(f"plan: steps must be a list, got {_short(data['steps'])}")
        steps = tuple(Step.from_dict(s, i) for i, s in enumerate(data["steps"]))
        anytime = data.get("anytime") or []
        stats = data.get("stats") or {}
        solver = data.get("solver") or ""
        if not isinstance(solver, str):
            raise _fail(f"plan: solver must be a string, got {_short(solver)}")
        return cls(
            status=status,
            reason=reason,
            start_pose=_pose(data["start_pose"], "start_pose"),
            goal_pose=_pose(data["goal_pose"], "goal_pose"),
            reorientation_poses=np.array(rposes).reshape(-1, 7),
            steps=steps,
            cost=_number(data.get("cost"), "cost", optional=True),
            time_s=_number(data.get("time_s"), "time_s", optional=True),
            first_solution_s=_number(
                data.get("first_solution_s"), "first_solution_s", optional=True
            ),
            anytime=_array(anytime, (-1, 2), "anytime") if len(anytime) else np.zeros((0, 2)),
            solver=solver,
            stats=stats,
            arm_joints=tuple(data["arm_joints"]),
            finger_joints=tuple(data["finger_joints"]),
            problem_file=data.get("problem"),
            scene_file=data.get("scene"),
        )


def plan_paths(path: str | Path) -> tuple[Path, Path, Path]:
    """The plan, problem and scene file paths that :func:`save_plan` writes for ``path``.

    ``out/p.json`` gives ``out/p.json``, ``out/p.problem.json`` and ``out/p.scene.xml``.
    """
    path = Path(path)
    stem = path.name[: -len(".json")] if path.name.endswith(".json") else path.name
    return path, path.with_name(f"{stem}.problem.json"), path.with_name(f"{stem}.scene.xml")


def _json_ready(obj):
    """Convert numpy scalars/arrays inside ``stats`` for ``json.dumps``; NaN / inf become null."""
    if isinstance(obj, dict):
        return {str(k): _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_ready(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None  # JSON has no NaN / inf
    return obj


def save_plan(plan: Plan, path: str | Path, problem: Problem) -> Path:
    """Write ``PLAN.json`` with ``PLAN.problem.json`` and ``PLAN.scene.xml`` beside it.

    Args:
        plan: the plan.
        path: the plan file, e.g. ``out/plan.json``.
        problem: the problem the plan solves (written with mesh paths relative to the plan's
            directory; the scene MJCF via :func:`mjx_reorient.world.scene.write_scene_xml`).

    Returns:
        The plan file's path.
    """
    from mjx_reorient.world.scene import write_scene_xml

    plan_path, problem_path, scene_path = plan_paths(path)
    plan_path.parent.mkdir(parents=True, exist_ok=True)
    save_problem(problem, problem_path)
    write_scene_xml(problem, scene_path)
    d = plan.to_dict()
    d["problem"] = problem_path.name
    d["scene"] = scene_path.name
    d["stats"] = _json_ready(d["stats"])
    try:
        text = json.dumps(d, indent=1, allow_nan=False)
    except ValueError as e:
        raise _fail(f"plan: cannot be written as JSON ({e})") from None
    plan_path.write_text(text + "\n")
    return plan_path


def load_plan(path: str | Path) -> tuple[Plan, Problem]:
    """Read a plan file and the problem file it names.

    Returns:
        ``(plan, problem)``.

    Raises:
        InvalidPlan: one line, for a missing or unreadable file, bad JSON, a wrong format, missing
            fields, wrong shapes, NaN, an unknown step kind, or a missing or invalid problem file.
    """
    path = Path(path)
    data = read_json(path, "plan file", InvalidPlan)
    try:
        plan = Plan.from_dict(data)
    except InvalidPlan as e:
        raise _fail(f"{path}: {e}") from None
    if not plan.problem_file:
        raise _fail(f'{path}: "problem" must name the problem file (relative to the plan)')
    problem_path = path.parent / plan.problem_file
    if not problem_path.is_file():
        raise _fail(f"{path}: problem file {problem_path} not found")
    try:
        problem = load_problem(problem_path)
    except ReorientError as e:
        raise _fail(f"{path}: invalid problem file: {e}") from None
    return plan, problem


# ---------------------------------------------------------------------------------------------
# Kinematic check


@dataclass(frozen=True)
class CheckConfig:
    """Tolerances of :func:`check_plan`."""

    continuity_tol: float = 1e-6
    """Largest |difference| per joint in [rad] between a move's first waypoint and where the arm is."""
    limit_tol: float = 1e-6
    """Slack in [rad] on the joint limits."""
    max_waypoint_step: float = 0.05
    """Largest L2 distance in [rad] between consecutive waypoints of a move."""
    check_step: float = 0.01
    """Interpolation step in [rad] (L2) of the collision checks between waypoints."""
    contact_tol: float = 0.0
    """Contacts count only if they penetrate deeper than this, in [m]."""
    grasp_gap_tol: float = 0.004
    """Largest gap in [m] between each finger pad and the object at a grasp."""
    grasp_penetration_tol: float = 0.005
    """Largest penetration in [m] of a finger pad into the object at a grasp."""
    rest_tol: float = 0.002
    """A released object rests if its lowest point is within this of the table top, in [m]."""
    table_touch_depth: float = 0.003
    """While carried, the object may touch the table only if its lowest point is at most this far
    below the table top, in [m] ..."""
    lift_radius: float = 0.02
    """... and its origin is within this horizontal distance in [m] of where it was picked up or
    where it is set down (lifting off and setting down)."""
    release_pos_tol: float = 0.01
    """Largest distance in [m] of each release pose from its planned placement."""
    release_rot_tol: float = math.radians(5.0)
    """Largest angle in [rad] of each release pose from its planned placement."""
    goal_pos_tol: float = 0.01
    """Largest distance in [m] of the final object pose from the goal."""
    goal_rot_tol: float = math.radians(10.0)
    """Largest angle in [rad] of the final object pose from the goal."""
    pose_match_tol: float = 1e-6
    """Largest difference between the plan's start/goal poses and the problem's."""
    max_errors: int = 50
    """Errors listed at most; further ones are counted."""

    def __post_init__(self):
        from mjx_reorient.errors import InvalidConfig

        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidConfig(f"CheckConfig.{name} must be a finite number >= 0, got {v!r}")
        if self.check_step <= 0 or self.max_waypoint_step <= 0:
            raise InvalidConfig("CheckConfig.check_step and max_waypoint_step must be positive")


@dataclass
class CheckReport:
    """Outcome of :func:`check_plan`."""

    ok: bool
    """True iff the plan broke no rule."""
    errors: list[str]
    """One line per broken rule, naming the step index and waypoint (at most ``max_errors``)."""
    stats: dict
    """``n_steps``, ``n_moves``, ``n_waypoints``, ``n_configs_checked``, ``joint_path_rad``
    (summed L2 length of all moves), ``move_cost`` (:func:`~mjx_reorient.motion.costs.plan_metric` of
    the moves' path costs), ``n_releases``, ``final_pos_err`` [m], ``final_rot_err`` [rad],
    ``n_errors`` (including unlisted ones), ``check_time_s`` [s]."""

    def raise_if_invalid(self) -> None:
        """Raise InvalidPlan with the first error (and how many more) unless ``ok``."""
        if not self.ok:
            more = self.stats.get("n_errors", len(self.errors)) - 1
            raise _fail(self.errors[0] + (f" (and {more} more)" if more > 0 else ""))

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {"ok": self.ok, "errors": list(self.errors), "stats": _json_ready(self.stats)}


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(distance [m], rotation angle [rad]) between poses ``a`` and ``b`` (7,)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    dp = float(np.linalg.norm(a[:3] - b[:3]))
    dr = float(rotation_angle(quat_to_matrix(a[3:]), quat_to_matrix(b[3:])))
    return dp, dr


# Geom categories of the checker: robot links, finger pads, the hand, object, table, clutter.
_NONE, _ROBOT, _PAD, _HAND, _OBJECT, _TABLE, _CLUTTER = range(7)
_GRIPPER_OR_ROBOT = (_ROBOT, _PAD, _HAND)


class _Checker:
    """Kinematic replay of a plan on the problem's scene; host-side state and ids."""

    def __init__(self, problem: Problem, config: CheckConfig):
        from mjx_reorient.world.scene import Scene

        self.cfg = config
        self.problem = problem
        self.scene = Scene(problem)
        m = self.model = self.scene.model
        self.data = mujoco.MjData(m)
        self.tcp = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)
        cat = np.full(m.ngeom, _NONE)
        cat[self.scene.robot_geoms] = _ROBOT
        fingers = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b)
            for b in ("left_finger", "right_finger")
        ]
        self.pads = [int(g) for g in self.scene.robot_geoms if m.geom_bodyid[g] in fingers]
        self.left_pads = [g for g in self.pads if m.geom_bodyid[g] == fingers[0]]
        self.right_pads = [g for g in self.pads if m.geom_bodyid[g] == fingers[1]]
        cat[self.pads] = _PAD
        hand = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hand")
        cat[[g for g in self.scene.robot_geoms if m.geom_bodyid[g] == hand]] = _HAND
        cat[self.scene.object_geoms] = _OBJECT
        cat[self.scene.table_geom] = _TABLE
        cat[self.scene.clutter_geoms] = _CLUTTER
        self.cat = cat
        self.table_h = problem.table.height
        self.support = problem.obj.support
        self.errors: list[str] = []
        self.n_errors = 0
        self.n_configs = 0

    # -- state --------------------------------------------------------------------------------

    def set_state(
        self, q, finger: float, obj_T: np.ndarray | None, grasp_T: np.ndarray | None
    ) -> np.ndarray:
        """Pose the scene; with ``grasp_T`` the object follows the tcp. Returns the object's (4, 4)."""
        d = self.data
        d.qpos[self.scene.arm_qpos] = q
        d.qpos[self.scene.finger_qpos] = finger
        if grasp_T is not None:
            mujoco.mj_kinematics(self.model, d)
            obj_T = self.tcp_T() @ grasp_T
        a = self.scene.object_qpos
        d.qpos[a : a + 3] = obj_T[:3, 3]
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(obj_T[:3, :3]).reshape(-1))
        d.qpos[a + 3 : a + 7] = quat
        mujoco.mj_kinematics(self.model, d)
        return obj_T

    def tcp_T(self) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = self.data.site_xmat[self.tcp].reshape(3, 3)
        t[:3, 3] = self.data.site_xpos[self.tcp]
        return t

    def lowest(self, obj_T: np.ndarray) -> float:
        """z [m] of the object's lowest point at pose ``obj_T``."""
        return float((self.support @ obj_T[2, :3] + obj_T[2, 3]).min())

    # -- reporting ----------------------------------------------------------------------------

    def error(self, msg: str) -> None:
        self.n_errors += 1
        if len(self.errors) < self.cfg.max_errors:
            self.errors.append(msg)

    def gname(self, g: int) -> str:
        name = self.model.geom(g).name
        if self.cat[g] == _TABLE:
            return "the table"
        if self.cat[g] == _CLUTTER:
            b = self.model.body(self.model.geom_bodyid[g]).name
            return f"clutter '{b}'"
        if self.cat[g] == _OBJECT:
            return "the object"
        return f"'{name}'" if name else f"geom {g}"

    # -- contacts -----------------------------------------------------------------------------

    def violations(self, holding: bool, table_ok: bool) -> list[tuple[str, int, int, float]]:
        """Forbidden contacts of the posed scene: ``(rule, geom1, geom2, depth [m])``.

        Args:
            holding: the fingers grasp the object (pad-object contacts allowed; the object's
                contacts with the table and clutter are checked, else it rests and they are not).
            table_ok: object-table contact is allowed (lifting off / setting down).
        """
        m, d = self.model, self.data
        mujoco.mj_collision(m, d)
        out = []
        if d.ncon == 0:
            return out
        deep = np.nonzero(-d.contact.dist[: d.ncon] > self.cfg.contact_tol)[0]
        geoms = d.contact.geom[: d.ncon]
        for i in deep:
            depth = -float(d.contact.dist[i])
            g1, g2 = int(geoms[i, 0]), int(geoms[i, 1])
            ca, cb = int(self.cat[g1]), int(self.cat[g2])
            if _NONE in (ca, cb):
                continue
            if ca in _GRIPPER_OR_ROBOT and cb in _GRIPPER_OR_ROBOT:
                out.append(("self-collision", g1, g2, depth))
                continue
            if cb in _GRIPPER_OR_ROBOT:
                ca, cb, g1, g2 = cb, ca, g2, g1
            if ca in _GRIPPER_OR_ROBOT:
                if cb in (_TABLE, _CLUTTER):
                    out.append(("robot-obstacle", g1, g2, depth))
                elif cb == _OBJECT:
                    held_ok = holding and (
                        ca == _PAD or (ca == _HAND and depth <= self.cfg.grasp_penetration_tol)
                    )
                    if not held_ok:
                        out.append(("robot-object", g1, g2, depth))
                continue
            if cb == _OBJECT:
                ca, cb, g1, g2 = cb, ca, g2, g1
            if ca == _OBJECT and cb == _CLUTTER and holding:
                out.append(("object-clutter", g1, g2, depth))
            elif ca == _OBJECT and cb == _TABLE and holding and not table_ok:
                out.append(("object-table", g1, g2, depth))
        return out

    def describe(self, rule: str, g1: int, g2: int, depth: float) -> str:
        what = {
            "self-collision": "self-collision",
            "robot-obstacle": "robot touches an obstacle",
            "robot-object": "robot touches the object",
            "object-clutter": "carried object touches clutter",
            "object-table": "carried object touches the table away from its pick/place spot",
        }[rule]
        return f"{what}: {self.gname(g1)} and {self.gname(g2)} ({depth * 1000:.2f} mm deep)"

    # -- steps --------------------------------------------------------------------------------

    def check_move(
        self, i: int, step: Step, q_now, finger, obj_T, grasp_T, spots
    ) -> tuple[np.ndarray, np.ndarray]:
        """Check one move; returns the arm configuration and object pose at its end."""
        cfg = self.cfg
        q = step.q
        tag = f"step {i} (move{', holding' if grasp_T is not None else ''})"
        if step.holding != (grasp_T is not None):
            state = "holds" if grasp_T is not None else "does not hold"
            self.error(
                f"{tag}: says holding={str(step.holding).lower()} but the robot {state} the object"
            )
        jump = np.abs(q[0] - q_now)
        if jump.max() > cfg.continuity_tol:
            j = int(np.argmax(jump))
            self.error(
                f"{tag}: waypoint 0 does not start where the robot is (joint{j + 1} off by {jump[j]:.6f} rad)"
            )
        lo, hi = robot.JOINT_LOWER - cfg.limit_tol, robot.JOINT_UPPER + cfg.limit_tol
        bad = np.nonzero(np.any((q < lo) | (q > hi), axis=1))[0]
        if len(bad):
            k = int(bad[0])
            j = int(np.nonzero((q[k] < lo) | (q[k] > hi))[0][0])
            self.error(
                f"{tag}: waypoint {k} has joint{j + 1} = {q[k, j]:.4f} rad outside its limits "
                f"[{robot.JOINT_LOWER[j]:.4f}, {robot.JOINT_UPPER[j]:.4f}] ({len(bad)} waypoints out of limits)"
            )
        seg = np.linalg.norm(np.diff(q, axis=0), axis=1)
        far = np.nonzero(seg > cfg.max_waypoint_step + 1e-12)[0]
        if len(far):
            k = int(far[0])
            self.error(
                f"{tag}: waypoints {k} and {k + 1} are {seg[k]:.4f} rad apart (max {cfg.max_waypoint_step} rad; "
                f"{len(far)} such gaps)"
            )
        seen: set[str] = set()
        for k in range(len(q)):
            nsub = 1 if k == len(q) - 1 else max(1, int(math.ceil(seg[k] / cfg.check_step - 1e-9)))
            for s in range(nsub):
                t = s / nsub
                qk = q[k] if s == 0 else q[k] + t * (q[k + 1] - q[k])
                cur_T = self.set_state(qk, finger, obj_T, grasp_T)
                self.n_configs += 1
                table_ok = False
                if grasp_T is not None:
                    low = self.lowest(cur_T)
                    near = min(float(np.linalg.norm(cur_T[:2, 3] - p[:2])) for p in spots)
                    table_ok = (
                        low >= self.table_h - cfg.table_touch_depth and near <= cfg.lift_radius
                    )
                for rule, g1, g2, depth in self.violations(grasp_T is not None, table_ok):
                    if rule in seen:
                        continue
                    seen.add(rule)
                    where = (
                        f"waypoint {k}"
                        if s == 0
                        else f"between waypoints {k} and {k + 1} (at {t:.2f})"
                    )
                    self.error(f"{tag}: {where}: {self.describe(rule, g1, g2, depth)}")
        end_T = self.set_state(q[-1], finger, obj_T, grasp_T)
        return q[-1].copy(), end_T

    def check_grasp(self, i: int, step: Step, q_now, obj_T) -> bool:
        """Check the fingers at ``width / 2`` touch the object from both sides."""
        cfg, m, d = self.cfg, self.model, self.data
        w = float(step.width)
        tag = f"step {i} (grasp)"
        if not 0.0 <= w <= robot.MAX_OPENING + 1e-9:
            self.error(f"{tag}: width {w:.4f} m outside [0, {robot.MAX_OPENING}] m")
            return False
        self.set_state(q_now, w / 2, obj_T, None)
        ok = True
        fromto = np.zeros(6)
        for side, pads in (("left", self.left_pads), ("right", self.right_pads)):
            dist = min(
                mujoco.mj_geomDistance(m, d, p, o, 0.1, fromto)
                for p in pads
                for o in self.scene.object_geoms
            )
            if dist > cfg.grasp_gap_tol:
                self.error(
                    f"{tag}: {side} finger is {dist * 1000:.1f} mm from the object (max {cfg.grasp_gap_tol * 1000:.1f} mm)"
                )
                ok = False
            elif dist < -cfg.grasp_penetration_tol:
                self.error(
                    f"{tag}: {side} finger penetrates the object by {-dist * 1000:.1f} mm at width {w:.4f} m "
                    f"(max {cfg.grasp_penetration_tol * 1000:.1f} mm)"
                )
                ok = False
        if ok and not self._object_between_pads():
            self.error(f"{tag}: the object is not between the finger pads")
            ok = False
        for rule, g1, g2, depth in self.violations(holding=True, table_ok=True):
            self.error(f"{tag}: {self.describe(rule, g1, g2, depth)}")
            ok = False
        return ok

    def _object_between_pads(self) -> bool:
        """Whether rays along the closing direction, across the pad faces, hit the object."""
        m, d = self.model, self.data
        lp, rp = self.left_pads[0], self.right_pads[0]
        cl, cr = d.geom_xpos[lp].copy(), d.geom_xpos[rp].copy()
        gap = float(np.linalg.norm(cr - cl))
        if gap < 1e-9:
            return False
        u = (cr - cl) / gap
        zl = d.geom_xmat[lp].reshape(3, 3)[:, 2]
        hz = float(m.geom_size[lp][2]) if m.geom_type[lp] == mujoco.mjtGeom.mjGEOM_BOX else 0.0
        for s in np.linspace(-0.9, 0.9, 7) * hz:
            pnt = cl + s * zl
            for o in self.scene.object_geoms:
                if m.geom_type[o] == mujoco.mjtGeom.mjGEOM_MESH:
                    x = mujoco.mj_rayMesh(m, d, int(o), pnt, u)
                else:
                    x = mujoco.mj_rayGeom(
                        d.geom_xpos[o], d.geom_xmat[o], m.geom_size[o], pnt, u, m.geom_type[o]
                    )
                if 0.0 <= x <= gap:
                    return True
        return False

    def check_release(self, i: int, obj_T: np.ndarray, k: int, expected: list[np.ndarray]) -> None:
        cfg = self.cfg
        tag = f"step {i} (release {k})"
        pose = matrix_to_pose(obj_T)
        table = self.problem.table
        why = placements.check_resting(self.problem.obj, pose, table.height, tol=cfg.rest_tol)
        if why is not None:
            self.error(
                f"{tag}: the released object does not rest on the table: {why} (tolerance {cfg.rest_tol * 1000:.0f} mm)"
            )
        else:
            pts = self.support @ obj_T[:3, :3].T + obj_T[:3, 3]
            low = pts[pts[:, 2] <= pts[:, 2].min() + cfg.rest_tol]
            if not np.all(table.contains_xy(low[:, :2])):
                self.error(f"{tag}: the released object is not on the table top")
            elif (
                placements.support_margin(self.problem.obj, pose, table.height, tol=cfg.rest_tol)
                <= 0
            ):
                self.error(
                    f"{tag}: the released object would tip over (centre of mass outside its support)"
                )
        if k >= len(expected):
            self.error(
                f"{tag}: one release too many (the plan has {len(expected) - 1} reorientation poses and the goal)"
            )
            return
        dp, dr = pose_error(pose, expected[k])
        what = "the goal pose" if k == len(expected) - 1 else f"reorientation_poses[{k}]"
        if dp > cfg.release_pos_tol or dr > cfg.release_rot_tol:
            self.error(
                f"{tag}: the object is released {dp * 1000:.1f} mm / {math.degrees(dr):.1f} deg from {what} "
                f"(max {cfg.release_pos_tol * 1000:.0f} mm / {math.degrees(cfg.release_rot_tol):.0f} deg)"
            )

    def check_open(self, i: int, q_now, finger: float, obj_T) -> None:
        """After a release the opened fingers must be clear of everything."""
        self.set_state(q_now, finger, obj_T, None)
        for rule, g1, g2, depth in self.violations(holding=False, table_ok=False):
            self.error(
                f"step {i} (release): with the fingers open, {self.describe(rule, g1, g2, depth)}"
            )


def check_plan(plan: Plan, problem: Problem, config: CheckConfig = CheckConfig()) -> CheckReport:
    """Validate a plan kinematically against the problem's scene (no dynamics).

    The scene is :class:`mjx_reorient.world.scene.Scene` of ``problem``; each configuration is checked
    with MuJoCo's ``mj_kinematics`` + ``mj_collision``. The rules (tolerances in
    :class:`CheckConfig`):

    * A ``no_solution`` plan is valid iff it has no steps and a reason. A solved plan has steps,
      and its start and goal poses are the problem's.
    * Contacts count when MuJoCo reports them deeper than ``contact_tol`` (0: any penetration).
    * The first move starts at the problem's ``robot_q`` and each move where the arm stopped
      (``continuity_tol`` per joint); every waypoint is within the joint limits; consecutive
      waypoints are at most ``max_waypoint_step`` apart (L2); the straight lines between them are
      checked every ``check_step`` (L2).
    * Not holding (fingers at full opening before the first grasp, else at the last release's
      opening): no robot geom touches the table, clutter, the object or another robot link.
    * A grasp needs ``0 <= width <= 0.08`` m; at ``width / 2`` per finger each finger pad is
      within ``grasp_gap_tol`` of the object (or penetrates it by at most
      ``grasp_penetration_tol``, by ``mujoco.mj_geomDistance``), rays along the closing direction
      across the pads hit the object, and only the gripper touches it (pads at any depth, the
      hand up to ``grasp_penetration_tol``). The grasp fixes the
      object-in-tcp transform from the current object and ``tcp`` poses.
    * Holding: the object moves rigidly with the ``tcp``; the robot never touches table or clutter
      (nor itself), the object never touches clutter nor a robot geom other than the gripper (as
      at the grasp), and the
      object may touch the table only while lifting off or setting down, defined as: its lowest
      point is at most ``table_touch_depth`` below the table top and its origin is within
      ``lift_radius`` (horizontally) of its pick-up pose or of its pose at the next release.
    * A release (only while holding) leaves the object resting: lowest point within ``rest_tol``
      of the table top, on the table, centre of mass over its support. The k-th release pose is
      ``reorientation_poses[k]`` (the last one ``goal_pose``) within ``release_pos_tol`` /
      ``release_rot_tol``; then, with the fingers open, no robot geom touches anything.
    * The plan ends with the object released, after exactly ``len(reorientation_poses) + 1``
      releases, within ``goal_pos_tol`` / ``goal_rot_tol`` of the goal.

    Args:
        plan: the plan.
        problem: the problem it claims to solve.
        config: tolerances.

    Returns:
        A :class:`CheckReport`; errors name the step index and waypoint.
    """
    t0 = time.perf_counter()
    errors: list[str] = []
    stats: dict = {"n_steps": len(plan.steps), "n_moves": len(plan.moves)}
    if plan.status == "no_solution":
        if plan.steps:
            errors.append(f"a no_solution plan must have no steps (it has {len(plan.steps)})")
        if not plan.reason.strip():
            errors.append("a no_solution plan needs a reason")
        dp, dr = pose_error(problem.start_pose, problem.goal_pose)  # the object stays put
        stats.update(
            n_waypoints=0,
            n_configs_checked=0,
            joint_path_rad=0.0,
            move_cost=None,
            n_releases=0,
            final_pos_err=dp,
            final_rot_err=dr,
            n_errors=len(errors),
            check_time_s=time.perf_counter() - t0,
        )
        return CheckReport(ok=not errors, errors=errors, stats=stats)

    ck = _Checker(problem, config)
    if not plan.steps:
        ck.error("a solved plan has no steps")
    for name, a, b in (
        ("start_pose", plan.start_pose, problem.start_pose),
        ("goal_pose", plan.goal_pose, problem.goal_pose),
    ):
        dp, dr = pose_error(a, b)
        if dp > config.pose_match_tol or dr > math.sqrt(config.pose_match_tol):
            ck.error(
                f"plan: {name} differs from the problem's by {dp * 1000:.3f} mm / {math.degrees(dr):.3f} deg"
            )

    expected = [*plan.reorientation_poses, problem.goal_pose]
    q = np.asarray(problem.robot_q if problem.robot_q is not None else robot.HOME_Q, dtype=float)
    finger = robot.FINGER_MAX
    obj_T = pose_to_matrix(problem.start_pose)
    grasp_T: np.ndarray | None = None
    pick_pose = obj_T[:3, 3].copy()
    n_release = 0
    for i, step in enumerate(plan.steps):
        if step.kind == "move":
            spots = [pick_pose]
            if grasp_T is not None:
                spots.append(_set_down_spot(ck, plan.steps, i, finger, grasp_T))
            # A declared-but-false holding flag is reported; the replay follows the real state.
            q, obj_T = ck.check_move(i, step, q, finger, obj_T, grasp_T, spots)
            q = step.q[-1].copy()
        elif step.kind == "grasp":
            if grasp_T is not None:
                ck.error(f"step {i} (grasp): the robot already holds the object")
                continue
            ck.check_grasp(i, step, q, obj_T)
            finger = min(max(float(step.width) / 2, 0.0), robot.FINGER_MAX)
            ck.set_state(q, finger, obj_T, None)
            grasp_T = invert(ck.tcp_T()) @ obj_T
            pick_pose = obj_T[:3, 3].copy()
        else:
            if grasp_T is None:
                ck.error(f"step {i} (release): the robot does not hold the object")
                continue
            obj_T = ck.set_state(q, finger, None, grasp_T)
            ck.check_release(i, obj_T, n_release, expected)
            n_release += 1
            grasp_T = None
            w = robot.MAX_OPENING if step.width is None else float(step.width)
            if not 0.0 <= w <= robot.MAX_OPENING + 1e-9:
                ck.error(f"step {i} (release): width {w:.4f} m outside [0, {robot.MAX_OPENING}] m")
            finger = min(max(w / 2, 0.0), robot.FINGER_MAX)
            ck.check_open(i, q, finger, obj_T)
    if plan.steps:
        if grasp_T is not None:
            ck.error("plan: ends while still holding the object")
        if n_release != len(expected):
            ck.error(
                f"plan: {n_release} release(s), expected {len(expected)} "
                f"({len(plan.reorientation_poses)} reorientation pose(s) and the goal)"
            )
    final = matrix_to_pose(obj_T)
    dp, dr = pose_error(final, problem.goal_pose)
    if plan.steps and (dp > config.goal_pos_tol or dr > config.goal_rot_tol):
        ck.error(
            f"plan: the object ends {dp * 1000:.1f} mm / {math.degrees(dr):.1f} deg from the goal pose "
            f"(max {config.goal_pos_tol * 1000:.0f} mm / {math.degrees(config.goal_rot_tol):.0f} deg)"
        )
    moves = plan.moves
    if ck.n_errors > len(ck.errors):
        ck.errors.append(f"... and {ck.n_errors - len(ck.errors)} more error(s)")
    stats.update(
        n_waypoints=int(sum(len(s.q) for s in moves)),
        n_configs_checked=ck.n_configs,
        joint_path_rad=float(
            sum(np.linalg.norm(np.diff(s.q, axis=0), axis=1).sum() for s in moves)
        ),
        move_cost=plan_metric([path_cost(s.q) for s in moves]) if moves else None,
        n_releases=n_release,
        final_pos_err=dp,
        final_rot_err=dr,
        n_errors=ck.n_errors,
        check_time_s=time.perf_counter() - t0,
    )
    return CheckReport(ok=ck.n_errors == 0, errors=ck.errors, stats=stats)


def _set_down_spot(ck: _Checker, steps, i: int, finger: float, grasp_T: np.ndarray) -> np.ndarray:
    """Position (3,) of the carried object at the end of the holding moves that start at step ``i``."""
    last = None
    for s in steps[i:]:
        if s.kind != "move":
            break
        last = s
    q_end = last.q[-1]
    return ck.set_state(q_end, finger, None, grasp_T)[:3, 3].copy()
