"""Problem files (`mjx_reorient.problem/1`): the task of moving one object to a goal pose.

A problem names the target object (a mesh file with a scale, or a library object), its start and
goal poses on the table, optional clutter, the table and the robot's start configuration. Units are
metres and radians; poses are ``[x, y, z, qw, qx, qy, qz]`` of the object's own (scaled mesh) frame
in the world frame, which is the robot base frame (z up). Mesh paths are relative to the problem file.

Defaults: ``table`` = :class:`Table` defaults, ``clutter`` = none, ``robot_q`` = the Panda's home
configuration :data:`mjx_reorient.world.robot.HOME_Q`.

Resting is judged on the true surface (the mesh's vertices, not the collision pieces): a start,
goal or clutter pose whose lowest point is within
:data:`~mjx_reorient.world.problem_checks.SNAP_TOL` of the table top is moved vertically onto it,
and :attr:`Problem.notes` says so in one line each; beyond that it is refused. Clutter may not
overlap other clutter, the object's start pose or its goal pose. The checks live in
:mod:`~mjx_reorient.world.problem_checks`; the random problems of :func:`sample_problem` here.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mjx_reorient.errors import InvalidMesh, InvalidProblem
from mjx_reorient.geometry import check_pose, pose_to_matrix
from mjx_reorient.jsonio import read_json
from mjx_reorient.world import library, placements
from mjx_reorient.world import objects as objlib
from mjx_reorient.world.problem_checks import (  # the checks of a problem, named here too
    validate_problem,
    world_vertices,
)

__all__ = [
    "FORMAT",
    "Table",
    "Clutter",
    "Problem",
    "load_problem",
    "save_problem",
    "problem_from_dict",
    "validate_problem",
    "sample_problem",
    "SampleConfig",
]

FORMAT = "mjx_reorient.problem/1"


@dataclass(frozen=True)
class Table:
    """The table: an axis-aligned box whose top face is at ``height``.

    Attributes:
        center: (x, y) of the table top's centre in [m].
        half_size: (hx, hy) half extents of the top in [m].
        height: z of the top surface in [m].
        thickness: thickness of the table box in [m].
    """

    center: tuple[float, float] = (0.4, 0.0)
    half_size: tuple[float, float] = (0.5, 0.6)
    height: float = 0.0
    thickness: float = 0.05

    def contains_xy(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether points (..., 2) lie on the table top, at least ``margin`` [m] inside its edge."""
        xy = np.asarray(xy, dtype=float)
        d = np.abs(xy - np.asarray(self.center)) <= np.asarray(self.half_size) - margin
        return np.all(d, axis=-1)


@dataclass(frozen=True)
class Clutter:
    """A static obstacle resting on the table: a box (``half_size``) or an object model (``obj``).

    Attributes:
        pose: (7,) pose in the world frame.
        half_size: (3,) box half extents in [m] when the clutter is a box, else None.
        obj: the object model when the clutter is a mesh or library object, else None.
        source: how the problem file named it (kept for writing the problem back).
    """

    pose: np.ndarray
    half_size: tuple[float, float, float] | None = None
    obj: objlib.ObjectModel | None = None
    source: dict = field(default_factory=dict)

    def hull_vertices(self) -> list[np.ndarray]:
        """Vertices (V, 3) of each convex collision piece in the world frame, in [m]."""
        t = pose_to_matrix(self.pose)
        if self.half_size is not None:
            h = np.asarray(self.half_size)
            corners = (
                np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
            )
            pieces = [corners]
        else:
            pieces = [np.asarray(p.vertices) for p in self.obj.hulls]
        return [v @ t[:3, :3].T + t[:3, 3] for v in pieces]


@dataclass(frozen=True)
class Problem:
    """One reorientation task. See the module docstring for units and frames.

    Attributes:
        obj: the target object model.
        start_pose: (7,) the object's start pose.
        goal_pose: (7,) the object's goal pose.
        clutter: static obstacles on the table.
        table: the table.
        robot_q: (7,) the arm's start configuration in [rad].
        object_source: how the problem file named the object (``{"library": ...}`` or mesh/scale).
        base_dir: directory that relative mesh paths are resolved against.
        notes: one line per correction validation made (a pose snapped onto the table), for the
            CLI to print as warnings; empty if the file was used as written.
    """

    obj: objlib.ObjectModel
    start_pose: np.ndarray
    goal_pose: np.ndarray
    clutter: tuple[Clutter, ...] = ()
    table: Table = Table()
    robot_q: np.ndarray | None = None
    object_source: dict = field(default_factory=dict)
    base_dir: Path = Path(".")
    notes: tuple[str, ...] = ()

    def candidate_poses(self, m: int = 5, n: int = 6, seed: int | None = 0) -> np.ndarray:
        """The paper's reorientation candidates of this problem on its table, shape (N, 7), the
        goal last (:func:`~mjx_reorient.world.placements.candidate_poses`)."""
        return placements.candidate_poses(
            self.obj, self.start_pose, self.goal_pose, self.table.height, m, n, seed
        )

    def to_dict(self, relative_to: Path | None = None) -> dict:
        """The JSON-ready dict of this problem, mesh paths made relative to ``relative_to``."""
        from mjx_reorient.world.robot import HOME_Q

        def src(s: dict) -> dict:
            s = dict(s)
            if "mesh" in s and relative_to is not None:
                p = (self.base_dir / s["mesh"]).resolve()
                s["mesh"] = _relpath(p, relative_to)
            return s

        clutter = []
        for c in self.clutter:
            d = {"box": list(c.half_size)} if c.half_size is not None else src(c.source)
            d["pose"] = [float(v) for v in c.pose]
            clutter.append(d)
        q = HOME_Q if self.robot_q is None else self.robot_q
        return {
            "format": FORMAT,
            "object": src(self.object_source),
            "start_pose": [float(v) for v in self.start_pose],
            "goal_pose": [float(v) for v in self.goal_pose],
            "clutter": clutter,
            "table": {
                "center": list(self.table.center),
                "half_size": list(self.table.half_size),
                "height": self.table.height,
            },
            "robot_q": [float(v) for v in q],
        }


def _relpath(p: Path, base: Path) -> str:
    import os

    return os.path.relpath(p, base.resolve())


def _numbers(value, n: int, what: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidProblem(f"{what}: expected {n} numbers, got {value!r}") from None
    if a.shape != (n,):
        raise InvalidProblem(f"{what}: expected {n} numbers, got {value!r}")
    if not np.all(np.isfinite(a)):
        raise InvalidProblem(f"{what}: contains NaN or infinite values: {value!r}")
    return a


def _load_object(spec, base_dir: Path, what: str) -> tuple[objlib.ObjectModel, dict]:
    if not isinstance(spec, dict):
        raise InvalidProblem(
            f'{what}: expected an object like {{"library": name}} or {{"mesh": path, "scale": s}}'
        )
    if "library" in spec:
        return library.load_library_object(str(spec["library"])), {"library": str(spec["library"])}
    if "mesh" in spec:
        scale = spec.get("scale", 1.0)
        if not isinstance(scale, (int, float)) or not math.isfinite(scale) or scale <= 0:
            raise InvalidProblem(f"{what}: scale must be a positive number, got {scale!r}")
        path = base_dir / str(spec["mesh"])
        try:
            obj = objlib.load_mesh_object(path, scale=float(scale))
        except InvalidMesh as e:
            raise InvalidMesh(f"{what}: {e}") from None
        return obj, {"mesh": str(spec["mesh"]), "scale": float(scale)}
    raise InvalidProblem(f'{what}: needs a "library" name or a "mesh" path')


def problem_from_dict(data: dict, base_dir: Path = Path("."), validate: bool = True) -> Problem:
    """Build (and by default validate) a :class:`Problem` from its JSON dict.

    Raises:
        InvalidProblem: (or a subclass) with one line saying what is wrong.
    """
    from mjx_reorient.world.robot import HOME_Q, JOINT_LOWER, JOINT_UPPER

    if not isinstance(data, dict):
        raise InvalidProblem("problem: the top level must be a JSON object")
    if data.get("format") != FORMAT:
        raise InvalidProblem(f'problem: "format" must be "{FORMAT}", got {data.get("format")!r}')
    for key in ("object", "start_pose", "goal_pose"):
        if key not in data:
            raise InvalidProblem(f'problem: missing required field "{key}"')
    known = {"format", "object", "start_pose", "goal_pose", "clutter", "table", "robot_q"}
    extra = sorted(set(data) - known)
    if extra:
        raise InvalidProblem(f"problem: unknown field(s) {extra}; valid fields: {sorted(known)}")
    obj, source = _load_object(data["object"], base_dir, "object")
    start = check_pose(data["start_pose"], "start_pose")
    goal = check_pose(data["goal_pose"], "goal_pose")

    t = data.get("table", {}) or {}
    if not isinstance(t, dict):
        raise InvalidProblem("table: expected an object with center, half_size, height")
    defaults = Table()
    center = _numbers(t.get("center", defaults.center), 2, "table.center")
    half = _numbers(t.get("half_size", defaults.half_size), 2, "table.half_size")
    height = float(_numbers([t.get("height", defaults.height)], 1, "table.height")[0])
    if np.any(half <= 0):
        raise InvalidProblem(f"table.half_size must be positive, got {half.tolist()}")
    table = Table(center=tuple(center.tolist()), half_size=tuple(half.tolist()), height=height)

    clutter = []
    for i, c in enumerate(data.get("clutter", []) or []):
        what = f"clutter[{i}]"
        if not isinstance(c, dict) or "pose" not in c:
            raise InvalidProblem(
                f'{what}: expected {{"box": [hx, hy, hz], "pose": [...]}} or a mesh/library object with a pose'
            )
        pose = check_pose(c["pose"], f"{what}.pose")
        if "box" in c:
            h = _numbers(c["box"], 3, f"{what}.box")
            if np.any(h <= 0):
                raise InvalidProblem(f"{what}.box: half sizes must be positive, got {h.tolist()}")
            clutter.append(
                Clutter(pose=pose, half_size=tuple(h.tolist()), source={"box": h.tolist()})
            )
        else:
            cobj, csrc = _load_object({k: v for k, v in c.items() if k != "pose"}, base_dir, what)
            clutter.append(Clutter(pose=pose, obj=cobj, source=csrc))

    q = data.get("robot_q")
    if q is None:
        robot_q = HOME_Q.copy()
    else:
        robot_q = _numbers(q, 7, "robot_q")
        bad = np.nonzero((robot_q < JOINT_LOWER - 1e-9) | (robot_q > JOINT_UPPER + 1e-9))[0]
        if len(bad):
            j = int(bad[0])
            raise InvalidProblem(
                f"robot_q: joint{j + 1} = {robot_q[j]:.4f} rad is outside its limits "
                f"[{JOINT_LOWER[j]:.4f}, {JOINT_UPPER[j]:.4f}]"
            )
    problem = Problem(
        obj=obj,
        start_pose=start,
        goal_pose=goal,
        clutter=tuple(clutter),
        table=table,
        robot_q=robot_q,
        object_source=source,
        base_dir=Path(base_dir),
    )
    if validate:
        problem = validate_problem(problem)
    return problem


def load_problem(path: str | Path, validate: bool = True) -> Problem:
    """Read a problem JSON file.

    Raises:
        InvalidProblem: the file is missing, not JSON, or not a valid problem (one-line message).
    """
    path = Path(path)
    data = read_json(path, "problem file", InvalidProblem)
    try:
        return problem_from_dict(data, base_dir=path.parent, validate=validate)
    except InvalidProblem as e:
        raise type(e)(f"{path}: {e}") from None
    except InvalidMesh as e:
        raise InvalidMesh(f"{path}: {e}") from None


def save_problem(problem: Problem, path: str | Path) -> Path:
    """Write a problem as JSON; mesh paths become relative to the file's directory."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(problem.to_dict(relative_to=path.parent), indent=2) + "\n")
    return path


@dataclass(frozen=True)
class SampleConfig:
    """How :func:`sample_problem` draws a random problem from the object library.

    Attributes:
        n_clutter: number of clutter obstacles (the paper's protocol uses at least 5).
        reach: (r_min, r_max) distance in [m] of object positions from the robot base axis.
        max_angle: largest |azimuth| in [rad] of object positions around the base.
        clutter_reach: (r_min, r_max) in [m] for clutter positions.
        clutter_max_angle: largest |azimuth| in [rad] for clutter.
        box_fraction: share of clutter that is a box rather than a library object.
        clearance: free gap in [m] kept between footprints of different items.
        table: the table.
    """

    n_clutter: int = 5
    reach: tuple[float, float] = (0.40, 0.65)
    max_angle: float = 0.9
    clutter_reach: tuple[float, float] = (0.30, 0.75)
    clutter_max_angle: float = 1.3
    box_fraction: float = 0.5
    clearance: float = 0.04
    table: Table = Table()


def _resting_pose(obj: objlib.ObjectModel, stable, k: int, yaw: float, xy) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    rz = Rotation.from_euler("z", yaw).as_matrix()
    r = rz @ stable.rotations[k]
    q = Rotation.from_matrix(r).as_quat(scalar_first=True)
    return np.array([xy[0], xy[1], stable.heights[k], *q])


def _footprint(vertices: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre (2,) and radius [m] of a circle around the xy projection of world vertices."""
    c = 0.5 * (vertices[:, :2].min(0) + vertices[:, :2].max(0))
    return c, float(np.linalg.norm(vertices[:, :2] - c, axis=1).max())


def sample_problem(
    seed: int, config: SampleConfig = SampleConfig(), object_name: str | None = None
) -> Problem:
    """A random valid problem: a library object, start and goal resting poses, and clutter.

    Deterministic in ``seed``. The start and goal use different stable placements when the object
    has more than one, with random yaw; clutter keeps ``config.clearance`` from everything.
    """
    from mjx_reorient.world.robot import HOME_Q

    rng = np.random.default_rng(seed)
    table = config.table
    names = library.library_names()
    name = object_name or names[int(rng.integers(len(names)))]
    obj = library.load_library_object(name)
    stable = placements.stable_placements(obj, table_height=table.height)
    probs = np.asarray(stable.probs, dtype=float)
    probs = probs / probs.sum()

    def polar(reach, max_angle):
        r = rng.uniform(*reach)
        a = rng.uniform(-max_angle, max_angle)
        return np.array([r * np.cos(a), r * np.sin(a)])

    taken: list[tuple[np.ndarray, float]] = []

    def free(c, rad):
        return all(np.linalg.norm(c - c2) > rad + r2 + config.clearance for c2, r2 in taken)

    def place_object(exclude_k=None):
        for _ in range(200):
            k = int(rng.choice(len(probs), p=probs))
            if exclude_k is not None and len(probs) > 1 and k == exclude_k:
                continue
            pose = _resting_pose(
                obj, stable, k, rng.uniform(-np.pi, np.pi), polar(config.reach, config.max_angle)
            )
            c, rad = _footprint(world_vertices(obj, pose))
            if free(c, rad) and np.all(table.contains_xy(c, margin=rad)):
                taken.append((c, rad))
                return pose, k
        raise InvalidProblem(f"sample_problem(seed={seed}): could not place {name} without overlap")

    start, k0 = place_object()
    goal, _ = place_object(exclude_k=k0)

    clutter = []
    attempts = 0
    while len(clutter) < config.n_clutter and attempts < 500:
        attempts += 1
        xy = polar(config.clutter_reach, config.clutter_max_angle)
        if rng.uniform() < config.box_fraction:
            h = (rng.uniform(0.02, 0.05), rng.uniform(0.02, 0.05), rng.uniform(0.02, 0.06))
            yaw = rng.uniform(-np.pi, np.pi)
            pose = np.array(
                [xy[0], xy[1], table.height + h[2], np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
            )
            item = Clutter(pose=pose, half_size=h, source={"box": list(h)})
        else:
            cname = names[int(rng.integers(len(names)))]
            cobj = library.load_library_object(cname)
            cst = placements.stable_placements(cobj, table_height=table.height)
            k = int(np.argmax(cst.probs))
            pose = _resting_pose(cobj, cst, k, rng.uniform(-np.pi, np.pi), xy)
            item = Clutter(pose=pose, obj=cobj, source={"library": cname})
        c, rad = _footprint(np.concatenate(item.hull_vertices()))
        if free(c, rad) and np.all(table.contains_xy(c, margin=rad)):
            taken.append((c, rad))
            clutter.append(item)
    problem = Problem(
        obj=obj,
        start_pose=start,
        goal_pose=goal,
        clutter=tuple(clutter),
        table=table,
        robot_q=HOME_Q.copy(),
        object_source={"library": name},
    )
    return validate_problem(problem)
