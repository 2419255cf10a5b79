"""The run folder of a training run, and the :class:`RunContext` every stage receives.

Layout of ``run_dir``::

    config.json                  the resolved TrainConfig (written by the driver)
    logs/<stage>/metrics.csv     one row per logged step: step, wall_s, then the metrics
    logs/<stage>/events.out.*    the same scalars as TensorBoard event files (tensorboardX)
    plots/<stage>.png            every metric against step (matplotlib), redrawn by ``plot``
    ckpt/<stage>/<step:012d>/    Orbax checkpoints (:mod:`.checkpoint`)
    model/                       the exported model (:mod:`.export`)

A stage written against this API (the contract of the learning engineers)::

    start = 0
    if (s := run.checkpointer.latest_step("rpp")) is not None:
        state, start, _, _ = run.checkpointer.restore("rpp", state)
    log = run.logger("rpp", resume_step=start)
    for step in run.progress("rpp", total, initial=start):
        ...
        log.log(step + 1, reward=r, loss=l)
        if (step + 1) % every == 0:
            run.checkpointer.save("rpp", step + 1, state, network_config)
    log.close(); run.plot("rpp")

``resume_step`` drops CSV rows past the restored checkpoint (their steps are recomputed) and
continues the wall clock from the last kept row, so reward-against-time curves stay continuous.
"""

from __future__ import annotations

import csv
import math
import os
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from mjx_reorient.learn.checkpoint import Checkpointer

__all__ = ["RunContext", "StageLogger", "read_metrics", "Interrupted"]


class Interrupted(Exception):
    """Raised by a stage when ``RunContext.stop_after`` steps are done (simulated kill in tests)."""


def read_metrics(path: str | Path) -> list[dict[str, float]]:
    """Rows of a ``metrics.csv`` as dicts of floats (empty cells become NaN)."""
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return [
            {k: (float(v) if v not in ("", None) else math.nan) for k, v in row.items()}
            for row in csv.DictReader(f)
        ]


class StageLogger:
    """Scalar metrics of one stage to ``metrics.csv`` and TensorBoard.

    Columns: ``step``, ``wall_s``, then the metric names in the order they first appear; a row
    may leave metrics out (empty cells), and a new metric widens the file (earlier rows empty).

    Args:
        log_dir: ``logs/<stage>`` of the run.
        resume_step: keep only CSV rows with ``step <= resume_step`` (None: append to all rows;
            0: start afresh).
        tensorboard: also write TensorBoard event files.
    """

    def __init__(self, log_dir: Path, resume_step: int | None = 0, tensorboard: bool = True):
        self.dir = Path(log_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.dir / "metrics.csv"
        rows = read_metrics(self.csv_path)
        if resume_step is not None:
            rows = [r for r in rows if r["step"] <= resume_step]
        self._fields: list[str] | None = list(rows[0].keys()) if rows else None
        self._offset = rows[-1]["wall_s"] if rows else 0.0
        self._t0 = time.perf_counter()
        with self.csv_path.open("w", newline="") as f:
            if self._fields:
                w = csv.DictWriter(f, self._fields)
                w.writeheader()
                for r in rows:
                    w.writerow({k: _fmt(r.get(k)) for k in self._fields})
        self._tb = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self._tb = SummaryWriter(str(self.dir), flush_secs=10)

    def wall(self) -> float:
        """Seconds of this stage so far, including the time before a resume."""
        return self._offset + time.perf_counter() - self._t0

    def log(self, step: int, **metrics: float) -> None:
        """Append one row (``step`` = steps done) and the same scalars to TensorBoard."""
        row = {"step": int(step), "wall_s": round(self.wall(), 4)}
        row.update({k: float(v) for k, v in metrics.items()})
        if self._fields is None:
            self._fields = list(row.keys())
            with self.csv_path.open("w", newline="") as f:
                csv.DictWriter(f, self._fields).writeheader()
        extra = [k for k in row if k not in self._fields]
        if extra:  # a metric logged for the first time: rewrite the file with the wider header
            old = read_metrics(self.csv_path)
            self._fields += extra
            with self.csv_path.open("w", newline="") as f:
                w = csv.DictWriter(f, self._fields)
                w.writeheader()
                for r in old:
                    w.writerow({k: _fmt(r.get(k)) for k in self._fields})
        with self.csv_path.open("a", newline="") as f:
            csv.DictWriter(f, self._fields).writerow({k: _fmt(row.get(k)) for k in self._fields})
        if self._tb is not None:
            for k, v in metrics.items():
                if math.isfinite(float(v)):  # NaN = "not measured at this step" (empty in CSV)
                    self._tb.add_scalar(k, float(v), int(step), walltime=None)

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
            self._tb = None


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, float) and v.is_integer() and abs(v) < 2**53:
        return str(int(v))
    return repr(v) if isinstance(v, float) else str(v)


@dataclass
class RunContext:
    """What a training stage gets from the driver: where to write and how to report.

    Attributes:
        run_dir: the run folder (absolute).
        checkpointer: Orbax checkpoints under ``run_dir/ckpt``.
        show_progress: draw tqdm bars (off in tests and with ``--no-progress``).
        tensorboard: write TensorBoard event files beside the CSV logs.
        stop_after: if set, a stage raises :class:`Interrupted` once this many of its steps have
            been done in this process (after checkpointing), to test kill-and-resume.
    """

    run_dir: Path
    checkpointer: Checkpointer = None  # type: ignore[assignment]
    show_progress: bool = True
    tensorboard: bool = True
    stop_after: int | None = None
    _loggers: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        self.run_dir = Path(self.run_dir).absolute()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self.checkpointer is None:
            self.checkpointer = Checkpointer(self.run_dir / "ckpt")

    @property
    def log_dir(self) -> Path:
        return self.run_dir / "logs"

    @property
    def plot_dir(self) -> Path:
        return self.run_dir / "plots"

    def logger(self, stage: str, resume_step: int | None = 0) -> StageLogger:
        """A new :class:`StageLogger` for ``logs/<stage>`` (see the class for ``resume_step``)."""
        old = self._loggers.pop(stage, None)
        if old is not None:
            old.close()
        lg = StageLogger(
            self.log_dir / stage, resume_step=resume_step, tensorboard=self.tensorboard
        )
        self._loggers[stage] = lg
        return lg

    def progress(self, stage: str, total: int, initial: int = 0) -> Iterable[int]:
        """``range(initial, total)`` with a tqdm bar labelled ``stage``."""
        if not self.show_progress or os.environ.get("MJX_REORIENT_NO_PROGRESS"):
            return range(initial, total)
        from tqdm import tqdm

        return tqdm(range(initial, total), desc=stage, total=total, initial=initial, leave=True)

    def check_stop(self, done_here: int) -> None:
        """Raise :class:`Interrupted` when ``done_here`` steps reached ``stop_after``."""
        if self.stop_after is not None and done_here >= self.stop_after:
            raise Interrupted(f"stopped after {done_here} steps (stop_after)")

    def plot(self, stage: str, x: str = "step") -> Path | None:
        """Draw every metric of ``logs/<stage>/metrics.csv`` against ``x`` into ``plots/<stage>.png``."""
        rows = read_metrics(self.log_dir / stage / "metrics.csv")
        if not rows:
            return None
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        keys = [k for k in rows[0] if k not in ("step", "wall_s")]
        n = max(len(keys), 1)
        cols = min(n, 3)
        nrows = math.ceil(n / cols)
        fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.0 * nrows), squeeze=False)
        xs = [r[x] for r in rows]
        for ax, k in zip(axes.flat, keys, strict=False):
            ys = [r[k] for r in rows]
            pts = [(a, b) for a, b in zip(xs, ys, strict=True) if not math.isnan(b)]
            if pts:
                ax.plot(*zip(*pts, strict=True), lw=1.2)
            ax.set_title(k, fontsize=9)
            ax.set_xlabel(x, fontsize=8)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(keys) :]:
            ax.axis("off")
        fig.suptitle(f"{self.run_dir.name}: {stage}", fontsize=10)
        fig.tight_layout()
        self.plot_dir.mkdir(parents=True, exist_ok=True)
        out = self.plot_dir / f"{stage}.png"
        fig.savefig(out, dpi=90)
        plt.close(fig)
        return out

    def close(self) -> None:
        for lg in self._loggers.values():
            lg.close()
        self._loggers.clear()
