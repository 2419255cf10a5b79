"""What the PCE's label dataset holds: its settings (:class:`LabelConfig`), the outcome of a run
(:class:`LabelRun`) and the arrays of each query mode.

The dataset itself is made by :func:`mjx_reorient.batch.labels.generate_labels`; its files are
read and written by :mod:`mjx_reorient.batch.label_files`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from mjx_reorient.batch.encoding import ENCODINGS
from mjx_reorient.batch.planner_config import BatchedPlannerConfig
from mjx_reorient.errors import InvalidConfig

__all__ = [
    "ARRAYS",
    "FORMAT",
    "QUERY_MODES",
    "TIMING_KEYS",
    "LabelConfig",
    "LabelRun",
    "object_names",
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
ARRAYS = {
    "random": _COMMON + ("ik_ok", "hard"),
    "solver": _COMMON
    + ("kind", "stage", "final_retreat", "pose_a", "grasp_a", "pose_b", "grasp_b", "width"),
}
"""npz keys of each query mode (the layout in :mod:`mjx_reorient.batch.labels`)."""

TIMING_KEYS = ("ik_s", "plan_s", "compile_s", "verify_s", "fallback_s", "pieces_s")
"""Seconds a labeller counts (:attr:`LabelRun.timing` adds ``io_s`` and ``total_s``)."""


def object_names(objects: str) -> list[str]:
    """Library object names of :attr:`LabelConfig.objects` (a split or comma-separated names)."""
    from mjx_reorient.world.library import library_split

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
    """Solver mode: library objects of the scenes, a split of ``library.library_split``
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
        object_names(self.objects)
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
