"""Writing plans as they improve, and solving a folder of problems on every core.

:class:`PlanWriter` is the ``on_improvement`` callback of the CLI: the first feasible plan goes to
``--out`` as soon as the solver finds it (the problem and scene files beside it are written once,
before the first plan), and each better plan replaces it atomically (written to a temporary file
in the same folder, then ``os.replace``), so a reader, e.g. a robot's executor, always sees a
whole, valid plan file.

:func:`solve_batch` solves many problem files with a process pool (one solver per process, the
model loaded once per process), writes each plan beside its problem (``NAME.plan.json``) and
returns one :class:`BatchRow` per problem.
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

from mjx_reorient.errors import InvalidPlan, ReorientError

__all__ = ["PlanWriter", "BatchRow", "find_problems", "solve_batch", "write_summary"]


class PlanWriter:
    """Writes ``plan`` to ``out`` atomically on each call (the solver's ``on_improvement``).

    Args:
        out: the plan file (``PLAN.json``; ``PLAN.problem.json`` and ``PLAN.scene.xml`` beside it).
        problem: the problem being solved.

    Attributes:
        n_writes: plans written so far.
        first_write: ``time.perf_counter()`` when the first plan was on disk (None before).
    """

    def __init__(self, out: str | Path, problem):
        self.out = Path(out)
        self.problem = problem
        self.n_writes = 0
        self.first_write: float | None = None
        self._companions = False

    def __call__(self, plan) -> Path:
        from mjx_reorient.motion.plan import _json_ready, plan_paths  # one JSON conversion
        from mjx_reorient.world.problem import save_problem
        from mjx_reorient.world.scene import write_scene_xml

        plan_path, problem_path, scene_path = plan_paths(self.out)
        if not self._companions:
            plan_path.parent.mkdir(parents=True, exist_ok=True)
            save_problem(self.problem, problem_path)
            write_scene_xml(self.problem, scene_path)
            self._companions = True
        d = plan.to_dict()
        d["problem"] = problem_path.name
        d["scene"] = scene_path.name
        d["stats"] = _json_ready(d["stats"])
        try:
            text = json.dumps(d, indent=1, allow_nan=False) + "\n"
        except ValueError as e:
            raise InvalidPlan(f"plan: cannot be written as JSON ({e})") from None
        tmp = plan_path.with_name(f".{plan_path.name}.{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, plan_path)
        self.n_writes += 1
        if self.first_write is None and plan.status == "solved":
            self.first_write = time.perf_counter()
        return plan_path


@dataclass
class BatchRow:
    """The outcome of one problem of a batch.

    Attributes:
        problem: the problem file.
        status: ``solved``, ``no_solution`` or ``error`` (the problem could not be solved at all).
        cost: the plan metric (None without a solution).
        time_s: the solver's wall-clock time in [s].
        first_solution_s: time to the first feasible plan in [s] (None without one).
        plan: the plan file written ("" on error).
        reason: why there is no solution, or the error.
    """

    problem: str
    status: str
    cost: float | None
    time_s: float | None
    first_solution_s: float | None
    plan: str
    reason: str = ""


def plan_path_for(problem_file: Path) -> Path:
    """``DIR/NAME.json`` -> ``DIR/NAME.plan.json``."""
    stem = problem_file.name[:-5] if problem_file.name.endswith(".json") else problem_file.name
    return problem_file.with_name(f"{stem}.plan.json")


def find_problems(folder: str | Path) -> list[Path]:
    """The problem files (format ``mjx_reorient.problem/1``) directly in ``folder``, sorted,
    without the problem copies that plans keep beside them (``*.plan.problem.json``)."""
    from mjx_reorient.errors import InvalidProblem
    from mjx_reorient.world.problem import FORMAT

    folder = Path(folder)
    if not folder.is_dir():
        raise InvalidProblem(f"{folder}: not a folder of problem files")
    out = []
    for f in sorted(folder.glob("*.json")):
        if f.name.endswith(".plan.problem.json") or f.name.endswith(".plan.json"):
            continue
        try:
            fmt = json.loads(f.read_text()).get("format")
        except (OSError, ValueError, AttributeError):
            continue
        if fmt == FORMAT:
            out.append(f)
    return out


_WORKER: dict = {}


def _init_worker(solver: str, config, model_dir) -> None:
    from mjx_reorient.search.model import LEARNED

    _WORKER.update(solver=solver, config=config, model=None)
    if solver in LEARNED:
        from mjx_reorient.search.model import get_model

        _WORKER["model"] = get_model(model_dir)


def _solve_one(problem_file: str) -> BatchRow:
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.world.problem import load_problem

    out = plan_path_for(Path(problem_file))
    try:
        problem = load_problem(problem_file)
        writer = PlanWriter(out, problem)
        plan = solve(
            problem, _WORKER["solver"], _WORKER["config"], _WORKER["model"], on_improvement=writer
        )
        writer(plan)
    except ReorientError as e:
        return BatchRow(problem_file, "error", None, None, None, "", str(e))
    return BatchRow(
        problem_file,
        plan.status,
        plan.cost,
        plan.time_s,
        plan.first_solution_s,
        str(out),
        plan.reason,
    )


def solve_batch(
    problems: list[Path], solver: str, config, model_dir=None, workers: int | None = None
) -> list[BatchRow]:
    """Solve every problem file, ``workers`` processes at a time (default: every core).

    The model is loaded once per process (before its first problem; an invalid model raises
    :class:`~mjx_reorient.errors.InvalidModel` here, before any work). Rows are in the order of
    ``problems``.
    """
    from mjx_reorient.search.model import LEARNED

    if solver in LEARNED:  # fail fast, in this process, on a bad model
        from mjx_reorient.search.model import get_model

        get_model(model_dir)
    workers = max(1, min(workers or os.cpu_count() or 1, len(problems) or 1))
    files = [str(p) for p in problems]
    if workers == 1:
        _init_worker(solver, config, model_dir)
        return [_solve_one(f) for f in files]
    with ProcessPoolExecutor(
        workers, initializer=_init_worker, initargs=(solver, config, model_dir)
    ) as ex:
        return list(ex.map(_solve_one, files))


def write_summary(rows: list[BatchRow], path: str | Path) -> Path:
    """Write the rows as CSV (columns of :class:`BatchRow`)."""
    import csv

    path = Path(path)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(BatchRow.__dataclass_fields__))
        w.writeheader()
        for r in rows:
            w.writerow(asdict(r))
    return path
