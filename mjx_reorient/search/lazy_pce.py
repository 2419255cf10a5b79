"""The model's PCE only where it pays: from the first plan on (issue 15, the ablation).

The scene PCE's features (``batch.segment_features``: IK at the ends and along the straight
pieces) cost tens of milliseconds per call. With ``PriorityConfig.pce_from = "first_plan"`` (or a
model whose ``model.json`` holds ``"solver": {"pce_from": "first_plan"}``) the anytime solver
prices the chains with a constant until its first plan, so the first pass is ``--model none``'s
(the direct sequence first, grasp pairs in the grasp table's quality order, no feature cost).
When the first plan exists, :meth:`~mjx_reorient.search.chains.ChainBook.reprice` gives every
segment not yet planned the model's prediction (one call), and :func:`improve_known` plans the
chains already in the book that the model predicts to beat that plan, cheapest first, before the
other candidates' chains are added and priced (which takes the model a few hundred milliseconds):
the likeliest improvements come first. The RPP (candidate order) is the model's throughout.
"""

from __future__ import annotations

import numpy as np

from mjx_reorient.errors import InvalidModel

__all__ = ["MODES", "FirstPlanStandIn", "pce_from", "begin", "upgrade", "improve_known"]

MODES = ("start", "first_plan")
"""``PriorityConfig.pce_from`` values."""


class FirstPlanStandIn:
    """What the chain book prices with until the first plan: a constant ``m`` per segment (none
    predicted to fail, as ``--model none``), the pose encoding (no scene features computed).

    Args:
        model: the solver's model (kept as ``model``; its PCE takes over at the first plan).
        m: the constant ``m``.
    """

    encoding = "euler"
    features = "pose"

    def __init__(self, model, m: float = 4.0):
        self.model = model
        self.m = float(m)
        self.feasible_threshold = float("inf")

    def pce(self, x) -> np.ndarray:
        """(N,) the constant ``m`` for each of the N rows of ``x``."""
        return np.full(len(x), self.m, np.float32)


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
    search.book.model = FirstPlanStandIn(search.model)
    search.timing["pce_from"] = "first_plan"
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
