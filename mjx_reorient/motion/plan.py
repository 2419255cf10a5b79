"""Plan files (`mjx_reorient.plan/1`): the format a solver hands to the checker and to execution.

A *plan* is a sequence of steps that moves the Panda from the problem's ``robot_q``, picks the
object, places it at each reorientation pose in turn and finally at the goal pose. Steps are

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

:func:`load_plan` reads both referenced files: the problem, and the scene MJCF, which must compile
to the same geometry as the problem's scene (else the plan is refused;
:mod:`~mjx_reorient.world.scene_match`). The fields' checked values come from
:mod:`~mjx_reorient.motion.plan_fields`; the kinematic check of a plan lives in
:mod:`mjx_reorient.motion.check`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from mjx_reorient.errors import InvalidPlan, ReorientError
from mjx_reorient.geometry import quat_to_matrix, rotation_angle
from mjx_reorient.jsonio import read_json
from mjx_reorient.motion.plan_fields import _array, _fail, _number, _pose, _short
from mjx_reorient.world import robot
from mjx_reorient.world.problem import Problem, load_problem, save_problem
from mjx_reorient.world.scene_match import scene_mismatch

__all__ = [
    "FORMAT",
    "STEP_KINDS",
    "STATUSES",
    "Step",
    "Plan",
    "save_plan",
    "load_plan",
    "plan_paths",
    "load_plan_scene",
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

    @classmethod
    def solved(cls, problem: Problem, result, **fields) -> Plan:
        """The solved plan of ``problem`` that a planned sequence ``result`` gives (its
        ``steps``, ``reorientation_poses`` and ``cost``, as
        :class:`~mjx_reorient.motion.sequence.SequenceResult` holds them); ``fields``: the rest
        (solver, times, stats)."""
        return cls(
            status="solved",
            start_pose=problem.start_pose,
            goal_pose=problem.goal_pose,
            steps=tuple(result.steps),
            reorientation_poses=result.reorientation_poses,
            cost=result.cost,
            **fields,
        )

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
    """Read a plan file, the problem file it names, and verify the scene file it names.

    Returns:
        ``(plan, problem)``; :func:`load_plan_scene` also returns the verified scene.

    Raises:
        InvalidPlan: one line, for a missing or unreadable file, bad JSON, a wrong format, missing
            fields, wrong shapes, NaN, an unknown step kind, a missing or invalid problem file, or
            a missing scene file or one whose geometry differs from the problem's scene.
    """
    plan, problem, _ = load_plan_scene(path)
    return plan, problem


def load_plan_scene(path: str | Path):
    """:func:`load_plan`, also returning the problem's :class:`~mjx_reorient.world.scene.Scene`.

    The plan's ``scene`` MJCF is compiled and compared with the scene built from the problem
    (geoms, bodies, meshes, initial state, within 1e-5; mesh vertices within 1e-4 m); the returned scene is that (identical)
    scene, with its ids resolved, for checking or execution.

    Returns:
        ``(plan, problem, scene)``.
    """
    from mjx_reorient.world.scene import Scene

    path = Path(path)
    data = read_json(path, "plan file", InvalidPlan)
    try:
        plan = Plan.from_dict(data)
    except InvalidPlan as e:
        raise _fail(f"{path}: {e}") from None
    problem_path = _named_file(path, plan.problem_file, "problem", "problem file")
    try:
        problem = load_problem(problem_path)
    except ReorientError as e:
        raise _fail(f"{path}: invalid problem file: {e}") from None
    scene_path = _named_file(path, plan.scene_file, "scene", "scene MJCF file")
    try:
        model = mujoco.MjModel.from_xml_path(str(scene_path))
    except Exception as e:  # MuJoCo's parser raises ValueError and others
        raise _fail(f"{path}: scene file {scene_path} does not load: {e}") from None
    scene = Scene(problem)
    why = scene_mismatch(model, scene.model)
    if why is not None:
        raise _fail(
            f"{path}: scene file {scene_path} does not match problem file {problem_path}: {why}"
        )
    return plan, problem, scene


def _named_file(path: Path, name: str, key: str, what: str) -> Path:
    """The file a plan file names under ``key`` (relative to the plan), which must exist."""
    if not name:
        raise _fail(f'{path}: "{key}" must name the {what} (relative to the plan)')
    named = path.parent / name
    if not named.is_file():
        raise _fail(f"{path}: {key} file {named} not found")
    return named


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(distance [m], rotation angle [rad]) between poses ``a`` and ``b`` (7,)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    dp = float(np.linalg.norm(a[:3] - b[:3]))
    dr = float(rotation_angle(quat_to_matrix(a[3:]), quat_to_matrix(b[3:])))
    return dp, dr
