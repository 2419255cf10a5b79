"""The model's PCE only where it pays: from the first plan on (issue 15, the ablation).

The scene PCE's features (``batch.segment_features``: IK at the ends and along the straight
pieces) cost tens of milliseconds per call. With ``PriorityConfig.pce_from = "first_plan"`` (or a
model whose ``model.json`` holds ``"solver": {"pce_from": "first_plan"}``) the anytime solver
prices the chains with a constant until its first plan, so the first pass is ``--model none``'s
(the direct sequence first, grasp pairs in the grasp table's quality order, no feature cost), or
with the pose-encoded model that ``solver.first_pass_model`` names (a folder relative to the
model's, e.g. the paper's MLP).
When the first plan exists, :meth:`~mjx_reorient.search.chains.ChainBook.reprice` gives every
segment not yet planned the model's prediction (one call), and :func:`improve_known` plans the
chains already in the book that the model predicts to beat that plan, cheapest first, before the
other candidates' chains are added and priced (which takes the model a few hundred milliseconds):
the likeliest improvements come first. The RPP (candidate order) is the model's throughout.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mjx_reorient.errors import InvalidModel

__all__ = ["MODES", "FirstPlanStandIn", "pce_from", "begin", "upgrade", "improve_known"]

MODES = ("start", "first_plan")
"""``PriorityConfig.pce_from`` values."""


class FirstPlanStandIn:
    """What the chain book prices with until the first plan: a constant ``m`` per segment (none
    predicted to fail, as ``--model none``), the pose encoding (no scene features computed); or
    a pose-encoded PCE ``cheap`` (e.g. the paper's MLP: microseconds per call).

    Args:
        model: the solver's model (kept as ``model``; its PCE takes over at the first plan).
        m: the constant ``m`` (without ``cheap``).
        cheap: a loaded model whose PCE reads the pose encoding, or None.
    """

    features = "pose"

    def __init__(self, model, m: float = 4.0, cheap=None):
        self.model, self.m, self.cheap = model, float(m), cheap
        self.encoding = cheap.encoding if cheap is not None else "euler"
        thr = cheap.feasible_threshold if cheap is not None else float("inf")
        self.feasible_threshold = float(thr)

    def pce(self, x) -> np.ndarray:
        """(N,) ``cheap``'s prediction, else the constant ``m``, for each of the N rows of ``x``."""
        if self.cheap is not None:
            return np.asarray(self.cheap.pce(x), np.float32)
        return np.full(len(x), self.m, np.float32)


def _cheap_model(model):
    """The pose-encoded model that ``model.json``'s ``solver.first_pass_model`` names (relative to
    the model folder), or None."""
    meta = getattr(model, "meta", None) or {}
    name = (meta.get("solver") or {}).get("first_pass_model")
    if not name:
        return None
    from mjx_reorient.search.model import get_model

    base = Path(getattr(model, "model_dir", "."))
    cheap = get_model(base / name)
    if getattr(cheap, "features", "pose") != "pose":
        raise InvalidModel(f"{base}: solver.first_pass_model {name!r} is not a pose-encoded PCE")
    return cheap


def pce_from(config, model) -> str:
    """``config.priority.pce_from``, else the model's ``model.json`` ``solver.pce_from``, else
    ``"start"``.

    Raises:
        InvalidModel: the model names a value not in :data:`MODES`.
    """
    mode = config.priority.pce_from
    if mode is not None:
        return mode
    meta = getattr(model, "meta", None) or {}
    mode = (meta.get("solver") or {}).get("pce_from", "start")
    if mode not in MODES:
        where = getattr(model, "model_dir", "the model")
        raise InvalidModel(f"{where}: solver.pce_from {mode!r} is not one of {MODES}")
    return mode


def begin(search) -> bool:
    """Put the stand-in into ``search``'s chain book when its mode is ``"first_plan"`` (before
    any chain is added). Returns whether it did."""
    if pce_from(search.config, search.model) != "first_plan":
        return False
    if len(search.book.chains):
        raise RuntimeError("lazy_pce.begin: the chain book already holds chains")
    cheap = _cheap_model(search.model)
    search.book.model = FirstPlanStandIn(search.model, cheap=cheap)
    search.timing["pce_from"] = "first_plan"
    if cheap is not None:
        search.timing["first_pass_model"] = search.model.meta["solver"]["first_pass_model"]
    return True


def upgrade(search) -> None:
    """At the first plan: the book's segments not planned yet priced by the model's PCE."""
    book = search.book
    if isinstance(book.model, FirstPlanStandIn):
        n = book.reprice(book.model.model)
        search.timing["repriced_rows"] = n


def improve_known(search) -> int:
    """Plan the chains already in the book whose estimate (real costs where planned, the model's
    PCE elsewhere) is below the best plan's cost, least first, until none is left. Returns the
    number tried. Raises OutOfTime."""
    if search.best is None:
        return 0
    upgrade(search)
    n = 0
    while (c := search.next_chain(0.0)) is not None:
        search.try_chain(c)
        n += 1
    search.timing["improve_known_tried"] = n
    return n
