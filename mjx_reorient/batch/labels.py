"""The Path Cost Estimator's dataset: random end-effector start/goal poses labelled with real plans.

Each sample (the paper's Sec. IV-A) is a pair of tcp poses above the table of one of a few cluttered
scenes (``sample_problem(seed)``; the problem's object rests at its start pose and counts as one
more obstacle). Both poses are solved to arm configurations with IK (``ik.solve_ik_batch``, from the
home configuration, collision-free solutions only); the pair is planned with the batched RRT-Connect
(:mod:`mjx_reorient.batch.batched_planner`) and labelled with the paper's cost ``0.1 * path_len``, or
``costs.FAIL_COST`` = 20 when IK or planning fails (such samples are kept, as in the paper).

Poses: positions uniform in a sector of a cylinder around the base (radius ``reach``, azimuth
``max_angle``, height ``z_range`` above the table); orientations gripper-down with a uniform yaw and
a tilt of the approach axis up to ``max_tilt``. A share ``hard_fraction`` of the samples puts the
goal (and with probability 1/2 also the start) low over the table next to a clutter item or the
object, where straight lines collide and plans need detours.

Layout of ``out_dir``:

* ``config.json``: the resolved :class:`LabelConfig` and the backend, written first; a later run
  into the same directory must match it (else :class:`~mjx_reorient.errors.InvalidConfig`);
* ``chunks/chunk_<k>.npz``: samples ``k * chunk_size ...`` (written atomically, tmp + rename);
* ``train.npz``, ``test.npz``: arrays ``x`` (N, 16 or 22) encoded inputs
  (:mod:`mjx_reorient.batch.encoding`), ``start_pose`` /
  ``goal_pose`` (N, 7) tcp poses ``[x, y, z, qw, qx, qy, qz]``, ``q_start`` / ``q_goal`` (N, 7)
  (NaN where IK failed), ``cost`` (N,), ``success`` (N,), ``path_len`` (N,), ``scene_id`` (N,),
  ``ik_ok`` (N,), ``hard`` (N,), ``index`` (N,) global sample index;
* ``metadata.json``: seed, scenes, planner settings, encoding, code version, devices, timing.

Resumable: sample ``i`` depends only on ``(seed, i)`` (its poses come from
``np.random.default_rng([seed, i])`` and its planner key from ``fold_in(seed, i)``), so chunks can
be computed in any order and a killed run, started again with the same command, continues after the
last finished chunk and ends with exactly the dataset of an uninterrupted run.

Scaling out (:mod:`mjx_reorient.batch.sharding`): the planner's queries of a chunk are split over the
``devices`` of this process (``shard_map``), which gives the same labels as one device, so the
device count is recorded in ``metadata.json`` but is not part of ``config.json``: a run may be
continued on another number of devices. Under ``jax.distributed`` each process computes the chunks
``k % process_count == process_index`` into the shared ``out_dir``; the process that finds every
chunk present at its end writes ``train.npz``, ``test.npz`` and ``metadata.json``.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from mjx_reorient.batch import sharding
from mjx_reorient.batch.batched_planner import BatchedPlanner, BatchedPlannerConfig, resolve_backend
from mjx_reorient.batch.encoding import ENCODINGS, encode, input_dim
from mjx_reorient.errors import InvalidConfig
from mjx_reorient.geometry import pose_to_matrix
from mjx_reorient.motion import costs

__all__ = [
    "ENCODINGS",
    "LabelConfig",
    "LabelRun",
    "encode_poses",
    "input_dim",
    "sample_poses",
    "generate_labels",
    "load_labels",
]

QUERY_MODES = ("solver", "random")
"""Label query modes (:attr:`LabelConfig.queries`)."""

FORMAT = "mjx_reorient.labels/2"
"""Format tag written into ``config.json`` and ``metadata.json``."""

_COMMON = (
    "x",
    "start_pose",
    "goal_pose",
    "carrying",
    "extents",
    "q_start",
    "q_goal",
    "cost",
    "success",
    "path_len",
    "scene_id",
    "object_name",
    "index",
)
_ARRAYS = {
    "random": _COMMON + ("ik_ok", "hard"),
    "solver": _COMMON
    + ("kind", "stage", "final_retreat", "pose_a", "grasp_a", "pose_b", "grasp_b", "width"),
}
"""npz keys of each query mode (see the module docstring)."""


def _object_names(objects: str) -> list[str]:
    from mjx_reorient.world.objects import library_split

    if objects in ("train", "test", "all"):
        return library_split(objects)
    names = [n.strip() for n in str(objects).split(",") if n.strip()]
    if not names:
        raise InvalidConfig(f"LabelConfig.objects: no object names in {objects!r}")
    valid = set(library_split("all"))
    bad = [n for n in names if n not in valid]
    if bad:
        raise InvalidConfig(
            f"LabelConfig.objects: unknown library objects {bad}; valid: 'train', 'test', 'all' "
            "or names such as box_00"
        )
    return names


@dataclass(frozen=True)
class LabelConfig:
    """What :func:`generate_labels` produces (every field except ``chunk_size`` shapes the data)."""

    n_train: int = 10000
    """Samples of the training split (global indices ``0 .. n_train - 1``)."""
    n_test: int = 2500
    """Samples of the test split (indices ``n_train .. n_train + n_test - 1``)."""
    seed: int = 0
    """Seed of the poses (``default_rng([seed, i])`` per sample) and of the planner's key."""
    scene_seeds: tuple[int, ...] = (0, 1, 2, 3)
    """``sample_problem(seed)`` scenes; each sample draws one uniformly. The object rests at the
    problem's start pose and is an obstacle like the clutter."""
    n_clutter: int = 5
    """Clutter items per scene (``SampleConfig.n_clutter``)."""
    hard_fraction: float = 0.5
    """Share of samples whose goal (and with probability 1/2 the start) is low next to clutter."""
    reach: tuple[float, float] = (0.30, 0.70)
    """(min, max) horizontal distance in [m] of tcp positions from the base axis."""
    max_angle: float = 1.3
    """Largest |azimuth| in [rad] of tcp positions around the base (0 = straight ahead, +x)."""
    z_range: tuple[float, float] = (0.05, 0.45)
    """(min, max) height in [m] of tcp positions above the table top."""
    hard_z_range: tuple[float, float] = (0.02, 0.15)
    """(min, max) tcp height in [m] above the table of the hard poses."""
    hard_radius: float = 0.15
    """Largest horizontal distance in [m] of a hard pose from the clutter item it is next to."""
    max_tilt: float = 0.6
    """Largest angle in [rad] between the approach axis and straight down."""
    queries: str = "solver"
    """``"solver"``: the sequencer's segments between grasps of library objects at stable and
    candidate poses (:mod:`mjx_reorient.batch.queries`, labelled by
    :mod:`mjx_reorient.batch.segment_labels`); ``"random"``: the paper's random tcp pose pairs
    with an empty hand and no straight pieces."""
    objects: str = "train"
    """Solver mode: library objects of the scenes, a split of ``objects.library_split``
    (``"train"``, ``"test"`` = the held-out objects, ``"all"``) or comma-separated names."""
    encoding: str = "euler"
    """Input encoding, one of :data:`ENCODINGS` (``"euler"``: the paper's pose pair + carrying +
    extents, 16-D; columns in :mod:`mjx_reorient.batch.encoding`)."""
    ik_seeds: int = 8
    """Random IK restarts after the home configuration (``IKConfig.n_seeds``)."""
    planner: BatchedPlannerConfig = field(default_factory=BatchedPlannerConfig)
    """Settings of the batched planner."""
    chunk_size: int = 2048
    """Samples per chunk file; changes only how work is split, never the data."""

    def __post_init__(self):
        for name in ("n_train", "n_test", "n_clutter", "ik_seeds"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
                raise InvalidConfig(f"LabelConfig.{name} must be an integer >= 0, got {v!r}")
        if self.n_train + self.n_test < 1:
            raise InvalidConfig("LabelConfig: n_train + n_test must be >= 1")
        if not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise InvalidConfig(f"LabelConfig.seed must be an integer >= 0, got {self.seed!r}")
        if not isinstance(self.chunk_size, (int, np.integer)) or self.chunk_size < 1:
            raise InvalidConfig(
                f"LabelConfig.chunk_size must be a positive integer, got {self.chunk_size!r}"
            )
        seeds = tuple(self.scene_seeds)
        if not seeds or any(not isinstance(s, (int, np.integer)) or s < 0 for s in seeds):
            raise InvalidConfig(
                f"LabelConfig.scene_seeds must be integers >= 0, got {self.scene_seeds!r}"
            )
        object.__setattr__(self, "scene_seeds", tuple(int(s) for s in seeds))
        if self.queries not in QUERY_MODES:
            raise InvalidConfig(
                f"LabelConfig.queries: {self.queries!r} not known; valid: {list(QUERY_MODES)}"
            )
        _object_names(self.objects)
        if self.encoding not in ENCODINGS:
            raise InvalidConfig(
                f"LabelConfig.encoding: {self.encoding!r} not known; valid: {list(ENCODINGS)}"
            )
        if not 0.0 <= self.hard_fraction <= 1.0:
            raise InvalidConfig(
                f"LabelConfig.hard_fraction must lie in [0, 1], got {self.hard_fraction!r}"
            )
        for name in ("reach", "z_range", "hard_z_range"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
                raise InvalidConfig(
                    f"LabelConfig.{name} must be (min, max) with 0 <= min <= max, got {(lo, hi)}"
                )
            object.__setattr__(self, name, (float(lo), float(hi)))
        if not 0 < self.max_angle <= math.pi:
            raise InvalidConfig(
                f"LabelConfig.max_angle must lie in (0, pi], got {self.max_angle!r}"
            )
        if not 0 <= self.max_tilt <= math.pi / 2:
            raise InvalidConfig(
                f"LabelConfig.max_tilt must lie in [0, pi/2], got {self.max_tilt!r}"
            )
        if not self.hard_radius >= 0:
            raise InvalidConfig(f"LabelConfig.hard_radius must be >= 0, got {self.hard_radius!r}")
        if not isinstance(self.planner, BatchedPlannerConfig):
            raise InvalidConfig("LabelConfig.planner must be a BatchedPlannerConfig")

    @property
    def n_total(self) -> int:
        """Samples of both splits."""
        return self.n_train + self.n_test

    @property
    def n_chunks(self) -> int:
        """Chunk files of a complete run."""
        return -(-self.n_total // self.chunk_size)

    def to_dict(self) -> dict:
        """JSON-ready dict of every field (the planner's as a nested dict)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["planner"] = self.planner.to_dict()
        for k in ("scene_seeds", "reach", "z_range", "hard_z_range"):
            d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: dict) -> LabelConfig:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        d["planner"] = BatchedPlannerConfig(**d.get("planner", {}))
        for k in ("scene_seeds", "reach", "z_range", "hard_z_range"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)


@dataclass(frozen=True)
class LabelRun:
    """Outcome of :func:`generate_labels`.

    Attributes:
        out_dir: the dataset directory.
        complete: whether every chunk exists and ``train.npz`` / ``test.npz`` are written.
        chunks_done: chunk files present at the end of the call.
        chunks_computed: chunk files this call computed (the rest were there already).
        samples_done: samples in the finished chunks.
        timing: seconds: ``total_s``, ``ik_s``, ``plan_s`` (of which ``compile_s``),
            ``verify_s``, ``io_s`` of this call.
        pending_elsewhere: missing chunks that other processes of a ``jax.distributed`` run
            compute (0 with one process).
    """

    out_dir: Path
    complete: bool
    chunks_done: int
    chunks_computed: int
    samples_done: int
    timing: dict = field(default_factory=dict)
    pending_elsewhere: int = 0


# ----------------------------------------------------------------------------------------------
# Pure parts: poses and encodings


def encode_poses(
    start_pose: np.ndarray,
    goal_pose: np.ndarray,
    encoding: str = "euler",
    carrying: np.ndarray | None = None,
    extents: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`mjx_reorient.batch.encoding.encode` of (N, 7) ``[x, y, z, qw, qx, qy, qz]`` poses.

    ``carrying`` defaults to False and ``extents`` to 0 (no object: the random-pose mode).

    Returns:
        (N, 16) or (N, 22) float32 (columns in :mod:`mjx_reorient.batch.encoding`).

    Raises:
        InvalidConfig: an unknown encoding or bad shapes.
    """
    sp = np.asarray(start_pose, float).reshape(-1, 7)
    gp = np.asarray(goal_pose, float).reshape(-1, 7)
    n = len(sp)
    carrying = np.zeros(n, bool) if carrying is None else carrying
    extents = np.zeros((n, 3)) if extents is None else extents
    return encode(pose_to_matrix(sp), pose_to_matrix(gp), carrying, extents, encoding)


def _down_rotation(rng: np.random.Generator, max_tilt: float) -> Rotation:
    """Gripper down (tcp z axis = -world z), uniform yaw, approach axis tilted by <= max_tilt."""
    yaw = rng.uniform(-np.pi, np.pi)
    tilt = rng.uniform(0.0, max_tilt)
    tilt_dir = rng.uniform(-np.pi, np.pi)
    down = Rotation.from_euler("zx", [yaw, np.pi])  # z axis down, yaw about the vertical
    axis = np.array([np.cos(tilt_dir), np.sin(tilt_dir), 0.0])
    return Rotation.from_rotvec(tilt * axis) * down


def _free_position(rng, cfg: LabelConfig, table_h: float) -> np.ndarray:
    r = math.sqrt(rng.uniform(cfg.reach[0] ** 2, cfg.reach[1] ** 2))
    a = rng.uniform(-cfg.max_angle, cfg.max_angle)
    z = table_h + rng.uniform(*cfg.z_range)
    return np.array([r * math.cos(a), r * math.sin(a), z])


def _hard_position(rng, cfg: LabelConfig, table_h: float, anchors: np.ndarray) -> np.ndarray:
    c = anchors[rng.integers(len(anchors))]
    rad = cfg.hard_radius * math.sqrt(rng.uniform())
    ang = rng.uniform(-np.pi, np.pi)
    z = table_h + rng.uniform(*cfg.hard_z_range)
    return np.array([c[0] + rad * math.cos(ang), c[1] + rad * math.sin(ang), z])


def sample_poses(
    cfg: LabelConfig, index: int, table_heights: list[float], anchors: list[np.ndarray]
) -> tuple[int, bool, np.ndarray, np.ndarray]:
    """The scene, hardness and tcp start/goal poses of global sample ``index`` (pure in its args).

    Args:
        cfg: the label settings.
        index: global sample index.
        table_heights: table top height [m] of each scene.
        anchors: per scene, (A, 2) xy [m] of the clutter items and the object.

    Returns:
        ``(scene_id, hard, start_pose (7,), goal_pose (7,))``.
    """
    rng = np.random.default_rng([cfg.seed, index])
    sid = int(rng.integers(len(cfg.scene_seeds)))
    hard = bool(rng.uniform() < cfg.hard_fraction)
    h = table_heights[sid]
    hard_start = hard and rng.uniform() < 0.5
    poses = []
    for is_hard in (hard_start, hard):
        if is_hard and len(anchors[sid]):
            p = _hard_position(rng, cfg, h, anchors[sid])
        else:
            p = _free_position(rng, cfg, h)
        q = _down_rotation(rng, cfg.max_tilt).as_quat(scalar_first=True)
        q = q if q[0] >= 0 else -q
        poses.append(np.concatenate([p, q]))
    return sid, hard, poses[0], poses[1]


# ----------------------------------------------------------------------------------------------
# The shell


def _atomic_write(path: Path, write) -> None:
    # Host name too: processes of several hosts may share the directory (and a pid).
    tmp = path.with_name(f".{path.name}.tmp{socket.gethostname()}.{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _save_npz(path: Path, arrays: dict) -> None:
    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())

    _atomic_write(path, write)


def _save_json(path: Path, data: dict) -> None:
    _atomic_write(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2) + "\n"))


def _git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _fingerprint(cfg: LabelConfig, backend: str) -> dict:
    d = cfg.to_dict()
    d.pop("chunk_size")
    return {"format": FORMAT, "backend": backend, "config": d}


class _Scenes:
    """The scenes of a run with their checkers (host) and planner parameters (device)."""

    def __init__(self, cfg: LabelConfig, backend: str):
        from mjx_reorient.batch import batched_planner as bp
        from mjx_reorient.motion.collision import CollisionChecker
        from mjx_reorient.world.problem import SampleConfig, sample_problem
        from mjx_reorient.world.scene import Scene

        self.problems = [
            sample_problem(s, SampleConfig(n_clutter=cfg.n_clutter)) for s in cfg.scene_seeds
        ]
        self.scenes = [Scene(p) for p in self.problems]
        self.checkers = [CollisionChecker(s) for s in self.scenes]
        self.table_heights = [p.table.height for p in self.problems]
        self.anchors = [
            np.array([c.pose[:2] for c in p.clutter] + [p.start_pose[:2]]) for p in self.problems
        ]
        self.seeds = cfg.scene_seeds
        self.object_names = [p.object_source.get("library", "mesh") for p in self.problems]
        self.backend = backend
        self.cpu = bp.mujoco_check_fn(self.checkers)
        if backend == "cpu":
            self.check = self.cpu
            self.params = [np.int32(i) for i in range(len(self.scenes))]
        else:
            from mjx_reorient.batch import collision_mjx

            # One padded size for every scene: one compiled planner serves them all.
            kernels = [collision_mjx.make_sphere_kernel(s) for s in self.scenes]
            sizes = collision_mjx.KernelSizes.covering(kernels)
            kernels = [collision_mjx.make_sphere_kernel(s, sizes=sizes) for s in self.scenes]
            self.check = bp.kernel_check_fn(collision_mjx.check_config, kernels[0])
            self.params = kernels

    def describe(self) -> list[dict]:
        return [
            {
                "seed": s,
                "object": p.object_source.get("library", p.object_source.get("mesh")),
                "object_pose": [float(v) for v in p.start_pose],
                "n_clutter": len(p.clutter),
                "table_height": p.table.height,
            }
            for s, p in zip(self.seeds, self.problems, strict=True)
        ]


def _solve_ik(
    scenes: _Scenes, sid: int, poses: np.ndarray, ik_seeds: int
) -> tuple[np.ndarray, np.ndarray]:
    from mjx_reorient.geometry import pose_to_matrix
    from mjx_reorient.motion import ik

    if len(poses) == 0:
        return np.zeros(0, bool), np.zeros((0, 7))
    res = ik.solve_ik_batch(
        scenes.scenes[sid],
        pose_to_matrix(poses),
        None,
        ik.IKConfig(n_seeds=ik_seeds),
        scenes.checkers[sid].is_valid,
    )
    ok = np.array([r.success for r in res])
    q = np.array([r.q if r.success else np.full(7, np.nan) for r in res])
    return ok, q


def _platform(backend: str) -> str | None:
    """Where the planner runs: MuJoCo C on the host's CPU devices, the kernel on JAX's default."""
    return "cpu" if backend == "cpu" else None


class _Labeller:
    def __init__(self, cfg: LabelConfig, backend: str, devices: int | None = None):
        self.cfg = cfg
        self.timing = dict(
            ik_s=0.0, plan_s=0.0, compile_s=0.0, verify_s=0.0, fallback_s=0.0, pieces_s=0.0
        )
        self.counts = dict(dense_rejected=0, replanned_on_cpu=0, rescued_on_cpu=0)
        if cfg.queries == "solver":
            from mjx_reorient.batch.queries import SceneSet
            from mjx_reorient.batch.segment_labels import SegmentLabeller
            from mjx_reorient.motion.sequence import SequenceConfig

            t0 = time.perf_counter()
            self.scene_set = SceneSet(cfg.scene_seeds, _object_names(cfg.objects), cfg.n_clutter)
            self.segments = SegmentLabeller(
                self.scene_set, SequenceConfig(), cfg.planner, cfg.ik_seeds, cfg.seed, backend
            )
            self.counts = self.segments.counts
            import jax

            self.devices = jax.local_devices(backend="cpu")[:1]
            self.setup_s = time.perf_counter() - t0
            return
        self.scenes = _Scenes(cfg, backend)
        mesh = sharding.query_mesh(devices, _platform(backend))
        self.devices = list(mesh.devices.flat)
        if len(self.devices) == 1:
            dev = self.devices[0] if backend == "cpu" else None  # MuJoCo C runs on the host
            self.planner = BatchedPlanner(self.scenes.check, cfg.planner, device=dev)
        else:
            self.planner = BatchedPlanner(self.scenes.check, cfg.planner, mesh=mesh)
        self._cpu_planner: BatchedPlanner | None = None

    def _cpu(self) -> BatchedPlanner:
        """The MuJoCo C planner for the GPU backend's second opinions, on the host's CPU."""
        if self._cpu_planner is None:
            import jax

            cfg = replace(self.cfg.planner, batch_size=min(256, self.cfg.planner.batch_size))
            cpu = jax.local_devices(backend="cpu")[0]
            self._cpu_planner = BatchedPlanner(self.scenes.cpu, cfg, device=cpu)
        return self._cpu_planner

    def describe(self) -> list[dict]:
        if self.cfg.queries == "solver":
            return [
                {"seed": s, **d}
                for s, d in zip(self.cfg.scene_seeds, self.scene_set.describe(), strict=True)
            ]
        return self.scenes.describe()

    def _solver_chunk(self, idx: np.ndarray) -> dict:
        from mjx_reorient.batch.queries import sample_queries
        from mjx_reorient.geometry import matrix_to_pose

        cfg = self.cfg
        q = sample_queries(self.scene_set, cfg.seed, idx)
        before = dict(self.segments.timing)
        lab = self.segments.label(q)
        for key in ("ik_s", "plan_s", "compile_s"):
            self.timing[key] += self.segments.timing[key] - before[key]
        self.timing["pieces_s"] += self.segments.timing["pieces_s"] - before["pieces_s"]
        names = np.array([self.scene_set.scenes[s].object_name for s in q.scene_id])
        return {
            "x": encode(q.start_tcp, q.goal_tcp, q.carrying, q.extents, cfg.encoding),
            "start_pose": matrix_to_pose(q.start_tcp),
            "goal_pose": matrix_to_pose(q.goal_tcp),
            "carrying": q.carrying,
            "extents": q.extents,
            "q_start": lab["q_start"],
            "q_goal": lab["q_goal"],
            "cost": lab["cost"],
            "success": lab["success"],
            "path_len": lab["path_len"],
            "scene_id": q.scene_id.astype(np.int32),
            "object_name": names,
            "index": idx.astype(np.int64),
            "kind": q.kind,
            "stage": lab["stage"],
            "final_retreat": q.final_retreat,
            "pose_a": q.pose_a,
            "grasp_a": q.grasp_a,
            "pose_b": q.pose_b,
            "grasp_b": q.grasp_b,
            "width": q.width,
        }

    def chunk(self, k: int) -> dict:
        """Arrays of chunk ``k`` (pure in (config, k) up to the backend)."""
        cfg = self.cfg
        lo = k * cfg.chunk_size
        idx = np.arange(lo, min(lo + cfg.chunk_size, cfg.n_total))
        if cfg.queries == "solver":
            return self._solver_chunk(idx)
        n = len(idx)
        sid = np.zeros(n, np.int32)
        hard = np.zeros(n, bool)
        sp = np.zeros((n, 7))
        gp = np.zeros((n, 7))
        for j, i in enumerate(idx):
            sid[j], hard[j], sp[j], gp[j] = sample_poses(
                cfg, int(i), self.scenes.table_heights, self.scenes.anchors
            )
        qs = np.full((n, 7), np.nan)
        qg = np.full((n, 7), np.nan)
        ik_ok = np.zeros(n, bool)
        cost = np.full(n, costs.FAIL_COST)
        success = np.zeros(n, bool)
        plen = np.zeros(n, np.int64)
        for s in range(len(self.scenes.scenes)):
            rows = np.flatnonzero(sid == s)
            t0 = time.perf_counter()
            ok_s, q_s = _solve_ik(self.scenes, s, sp[rows], cfg.ik_seeds)
            ok_g, q_g = _solve_ik(self.scenes, s, gp[rows], cfg.ik_seeds)
            self.timing["ik_s"] += time.perf_counter() - t0
            qs[rows], qg[rows] = q_s, q_g
            ik_ok[rows] = ok_s & ok_g
            go = rows[ik_ok[rows]]
            if len(go) == 0:
                continue
            t0 = time.perf_counter()
            res = self.planner.plan(
                qs[go], qg[go], seed=cfg.seed, query_ids=idx[go], params=self.scenes.params[s]
            )
            self.timing["plan_s"] += time.perf_counter() - t0
            self.timing["compile_s"] += res.timing["compile_s"]
            ok_p, cost_p, plen_p = res.success.copy(), res.cost.copy(), res.path_len.copy()
            if self.scenes.backend != "cpu":
                ok_p, cost_p, plen_p = self._verify(
                    s, res, qs[go], qg[go], idx[go], ok_p, cost_p, plen_p
                )
            success[go], cost[go], plen[go] = ok_p, cost_p, plen_p
        return {
            "x": encode_poses(sp, gp, cfg.encoding),
            "start_pose": sp,
            "goal_pose": gp,
            "carrying": np.zeros(n, bool),
            "extents": np.zeros((n, 3)),
            "q_start": qs,
            "q_goal": qg,
            "cost": cost,
            "success": success,
            "path_len": plen,
            "scene_id": sid,
            "object_name": np.array([self.scenes.object_names[j] for j in sid]),
            "ik_ok": ik_ok,
            "hard": hard,
            "index": idx.astype(np.int64),
        }

    def _verify(self, s, res, qs, qg, ids, ok, cost, plen):
        """GPU results checked against MuJoCo C: each path densely (0.01 rad, the project's padded
        checker); every query that failed on the kernel or whose path fails the dense check is
        planned again on the MuJoCo C backend, whose answer is final. So a GPU label is never a
        path MuJoCo C rejects, nor a failure caused only by the kernel's conservative padding."""
        t0 = time.perf_counter()
        checker = self.scenes.checkers[s]
        idx = np.flatnonzero(ok)
        dense = [checker.densify(res.path(j), 0.01) for j in idx]
        if dense:
            valid = checker.is_valid_batch(np.concatenate(dense))
            ends = np.cumsum([len(d) for d in dense])
            path_ok = np.array([v.all() for v in np.split(valid, ends[:-1])])
        else:
            path_ok = np.zeros(0, bool)
        self.timing["verify_s"] += time.perf_counter() - t0
        self.counts["dense_rejected"] += int(np.sum(~path_ok))
        redo = np.concatenate([idx[~path_ok], np.flatnonzero(~ok)]).astype(int)
        if len(redo) == 0:
            return ok, cost, plen
        t0 = time.perf_counter()
        again = self._cpu().plan(
            qs[redo], qg[redo], seed=self.cfg.seed, query_ids=ids[redo], params=np.int32(s)
        )
        self.timing["fallback_s"] += time.perf_counter() - t0
        self.timing["compile_s"] += again.timing["compile_s"]
        self.counts["replanned_on_cpu"] += len(redo)
        self.counts["rescued_on_cpu"] += int(np.sum(again.success & ~ok[redo]))
        ok[redo], cost[redo], plen[redo] = again.success, again.cost, again.path_len
        return ok, cost, plen


_LABELLERS: dict = {}
"""The last labeller built in this process (scenes, checkers, compiled planner), keyed by its
fingerprint, so that repeated calls with the same settings do not compile again."""


def _labeller(cfg: LabelConfig, backend: str, devices: int | None = None) -> _Labeller:
    key = json.dumps(_fingerprint(cfg, backend), sort_keys=True) + f"|devices={devices}"
    lab = _LABELLERS.get(key)
    if lab is None:
        _LABELLERS.clear()
        lab = _LABELLERS[key] = _Labeller(cfg, backend, devices)
    lab.cfg = cfg  # chunk_size may differ; it is not part of the fingerprint
    lab.timing = dict.fromkeys(lab.timing, 0.0)
    lab.counts = dict.fromkeys(lab.counts, 0)
    if cfg.queries == "solver":  # the segment labeller's own counters, reset in place
        lab.segments.counts.update(dict.fromkeys(lab.segments.counts, 0))
        lab.counts = lab.segments.counts
    return lab


def _chunk_path(out_dir: Path, k: int) -> Path:
    return out_dir / "chunks" / f"chunk_{k:05d}.npz"


def _load_chunk(path: Path, keys) -> dict | None:
    try:
        with np.load(path) as z:
            return {k: z[k] for k in keys}
    except (OSError, ValueError, KeyError, EOFError):
        return None


def _prepare_dir(out_dir: Path, fingerprint: dict) -> None:
    try:
        (out_dir / "chunks").mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InvalidConfig(f"out dir {out_dir}: cannot create it ({e.strerror})") from None
    if not os.access(out_dir, os.W_OK) or not os.access(out_dir / "chunks", os.W_OK):
        raise InvalidConfig(f"out dir {out_dir}: not writable")
    cfg_path = out_dir / "config.json"
    if cfg_path.exists():
        try:
            old = json.loads(cfg_path.read_text())
        except (OSError, json.JSONDecodeError):
            raise InvalidConfig(
                f"out dir {out_dir}: config.json is unreadable; use an empty directory"
            ) from None
        if old != fingerprint:
            diff = _first_difference(old, fingerprint)
            raise InvalidConfig(
                f"out dir {out_dir} holds a dataset with a different config ({diff}); "
                "use another --out or the same settings"
            )
    else:
        stray = list((out_dir / "chunks").glob("chunk_*.npz"))
        if stray or (out_dir / "train.npz").exists():
            raise InvalidConfig(
                f"out dir {out_dir} holds label files but no config.json; use an empty directory"
            )
        _save_json(cfg_path, fingerprint)


def _first_difference(a, b, prefix: str = "") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                return _first_difference(a.get(k), b.get(k), f"{prefix}{k}.")
    return f"{prefix.rstrip('.')}: {a!r} there, {b!r} now"


def _device(devices: list) -> dict:
    """The planner's devices of this process and the number of processes."""
    import jax

    d = devices[0]
    return {
        "platform": d.platform,
        "kind": getattr(d, "device_kind", str(d)),
        "jax": jax.__version__,
        "count": len(devices),
        "process_count": jax.process_count(),
    }


def _barrier(name: str) -> None:
    """Wait for every process of a ``jax.distributed`` run (no-op with one process)."""
    import jax

    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def generate_labels(
    config: LabelConfig,
    out_dir: str | Path,
    progress: bool = True,
    backend: str = "auto",
    max_chunks: int | None = None,
    devices: int | None = None,
) -> LabelRun:
    """Generate (or continue) the PCE dataset in ``out_dir``; see the module docstring.

    Args:
        config: what to generate.
        out_dir: dataset directory; created if missing.
        progress: show a tqdm progress bar (samples).
        backend: collision backend, ``"cpu"`` (MuJoCo C), ``"gpu"`` (sphere kernel) or
            ``"auto"`` (``jax.default_backend()``).
        max_chunks: compute at most this many missing chunks (of this process's share), then
            return (``complete`` False if some remain); None computes all.
        devices: how many of this process's devices the planner's queries are split over (the
            CPU devices for ``"cpu"``, JAX's default ones otherwise); None = all. The labels do
            not depend on it.

    Returns:
        A :class:`LabelRun`.

    Raises:
        InvalidConfig: a bad backend or device count, an unwritable directory, or a directory
            holding a dataset made with other settings.
    """
    import jax

    import mjx_reorient

    t_start = time.perf_counter()
    if not isinstance(config, LabelConfig):
        raise InvalidConfig(f"config: expected a LabelConfig, got {type(config).__name__}")
    backend = resolve_backend(backend)
    plan_devices = list(sharding.query_mesh(devices, _platform(backend)).devices.flat)
    out_dir = Path(out_dir)
    fp = _fingerprint(config, backend)
    n_proc = jax.process_count()
    # Process 0 writes config.json; the others then only compare with it. Everyone reaches the
    # barrier, also when process 0 fails, so that no process waits forever.
    error = None
    if jax.process_index() == 0:
        try:
            _prepare_dir(out_dir, fp)
        except InvalidConfig as e:
            error = e
    _barrier("mjx_reorient.batch.labels: out dir prepared")
    if error is not None:
        raise error
    if jax.process_index() != 0:
        _prepare_dir(out_dir, fp)

    def size(k):
        return min(config.chunk_size, config.n_total - k * config.chunk_size)

    keys = _ARRAYS[config.queries]
    mine = sharding.process_chunks(config.n_chunks)
    todo = [k for k in mine if _load_chunk(_chunk_path(out_dir, k), keys) is None]
    done_samples = sum(size(k) for k in mine if k not in todo)
    run_todo = todo if max_chunks is None else todo[: max(0, int(max_chunks))]
    labeller = None
    io_s = 0.0
    bar = None
    if progress:
        from tqdm import tqdm

        total = sum(size(k) for k in mine)
        desc = "labels" if n_proc == 1 else f"labels (process {jax.process_index()}/{n_proc})"
        bar = tqdm(total=total, initial=done_samples, unit="label", desc=desc)
    try:
        for k in run_todo:
            if labeller is None:
                labeller = _labeller(config, backend, devices)
            arrays = labeller.chunk(k)
            t0 = time.perf_counter()
            _save_npz(_chunk_path(out_dir, k), arrays)
            io_s += time.perf_counter() - t0
            done_samples += len(arrays["index"])
            if bar is not None:
                bar.update(len(arrays["index"]))
                bar.set_postfix(success=f"{arrays['success'].mean():.2f}")
    finally:
        if bar is not None:
            bar.close()

    remaining = len(todo) - len(run_todo)
    missing = []
    if n_proc > 1:  # the other processes' chunks too
        missing = [k for k in range(config.n_chunks) if k not in mine]
        missing = [k for k in missing if _load_chunk(_chunk_path(out_dir, k), keys) is None]
        remaining += len(missing)
        done_samples = (
            config.n_total
            - sum(size(k) for k in missing)
            - sum(size(k) for k in todo[len(run_todo) :])
        )
    timing = (
        dict(labeller.timing)
        if labeller
        else dict(ik_s=0.0, plan_s=0.0, compile_s=0.0, verify_s=0.0)
    )
    complete = remaining == 0
    if complete:
        t0 = time.perf_counter()
        parts = [_load_chunk(_chunk_path(out_dir, k), keys) for k in range(config.n_chunks)]
        data = {k: np.concatenate([p[k] for p in parts]) for k in keys}
        if not np.array_equal(data["index"], np.arange(config.n_total)):
            raise InvalidConfig(
                f"out dir {out_dir}: chunk files do not cover 0..{config.n_total - 1}; use an empty directory"
            )
        split = {"train": slice(0, config.n_train), "test": slice(config.n_train, config.n_total)}
        for name, sl in split.items():
            _save_npz(out_dir / f"{name}.npz", {k: v[sl] for k, v in data.items()})
        io_s += time.perf_counter() - t0
        timing["io_s"] = io_s
        timing["total_s"] = time.perf_counter() - t_start
        meta_path = out_dir / "metadata.json"
        old_meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
        scenes = labeller.describe() if labeller else old_meta.get("scenes")
        if scenes is None:
            scenes = [{"seed": s} for s in config.scene_seeds]
        counts = dict(old_meta.get("counts", {}))
        if labeller:
            for key, v in labeller.counts.items():
                counts[key] = counts.get(key, 0) + v if old_meta else v
        if config.queries == "random":
            counts.update(
                ik_failure_rate=float(1.0 - data["ik_ok"].mean()),
                hard_fraction=float(data["hard"].mean()),
            )
        else:
            from mjx_reorient.batch.segment_labels import STAGES

            counts["stages"] = {
                name: int(np.sum(data["stage"] == i)) for i, name in enumerate(STAGES)
            }
        counts.update(
            success_rate=float(data["success"].mean()),
            mean_cost_success=float(data["cost"][data["success"]].mean())
            if data["success"].any()
            else None,
            carrying_fraction=float(data["carrying"].mean()),
            mean_cost=float(data["cost"].mean()),
        )
        meta = {
            "format": FORMAT,
            "seed": config.seed,
            "n_train": config.n_train,
            "n_test": config.n_test,
            "encoding": config.encoding,
            "input_dim": input_dim(config.encoding),
            "scenes": scenes,
            "object": "the problem's object rests at its start pose and is an obstacle"
            if config.queries == "random"
            else "solver-domain segments (mjx_reorient.batch.queries)",
            "planner": config.planner.to_dict(),
            "config": config.to_dict(),
            "backend": backend,
            "code_version": {"mjx_reorient": mjx_reorient.__version__, "git_commit": _git_commit()},
            "device": _device(plan_devices),
            "timing": timing if labeller else old_meta.get("timing", timing),
            "counts": counts,
        }
        _save_json(meta_path, meta)
    else:
        timing["io_s"] = io_s
        timing["total_s"] = time.perf_counter() - t_start
    chunks_done = config.n_chunks - remaining
    return LabelRun(
        out_dir, complete, chunks_done, len(run_todo), done_samples, timing, len(missing)
    )


def load_labels(out_dir: str | Path, split: str = "train") -> dict[str, np.ndarray]:
    """Arrays of ``train.npz`` or ``test.npz`` of a finished dataset.

    Raises:
        InvalidConfig: an unknown split or a missing file.
    """
    if split not in ("train", "test"):
        raise InvalidConfig(f"split: {split!r} not known; valid: 'train', 'test'")
    path = Path(out_dir) / f"{split}.npz"
    if not path.exists():
        raise InvalidConfig(
            f"{path}: no such label file (run `mjx-reorient labels --out {out_dir}` first)"
        )
    with np.load(path) as z:
        return {k: z[k] for k in z.files}
