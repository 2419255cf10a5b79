"""Where the learned solvers find their model: ``--model DIR`` or the repository's ``models/default/``.

Only :mod:`mjx_reorient.learn.infer` is imported (numpy only, no JAX), and only when a model is
needed, so that ES and the CLI start without it.
"""

from __future__ import annotations

from pathlib import Path

from mjx_reorient.errors import InvalidModel

__all__ = ["DEFAULT_MODEL_DIR", "LEARNED", "default_solver", "get_model", "solver_model"]

LEARNED = ("anytime", "esce")
"""The solvers that use the learned model (PCE, RPP)."""

DEFAULT_MODEL_DIR = Path(__file__).resolve().parents[2] / "models" / "default"
"""The shipped model (``model.json`` + ``weights.npz``) of the repository."""


def get_model(model=None):
    """The model to use: ``model`` itself if it is one, else loaded from the directory it names,
    else from :data:`DEFAULT_MODEL_DIR`.

    Raises:
        InvalidModel: one line, when the directory is missing, incomplete or mismatched.
    """
    if model is not None and not isinstance(model, (str, Path)):
        return model
    path = Path(model) if model is not None else DEFAULT_MODEL_DIR
    try:
        from mjx_reorient.learn.infer import load_model
    except ModuleNotFoundError as e:  # the learning package is not part of this install
        raise InvalidModel(f"cannot load a model: {e.name} is not available") from None
    if not path.is_dir():
        hint = " (train one with `make train` or pass --model DIR)" if model is None else ""
        raise InvalidModel(f"model directory {path} not found{hint}")
    return load_model(path)


def solver_model(solver: str, model=None):
    """The model solver ``solver`` needs (:func:`get_model`), or None for one without (ES)."""
    return get_model(model) if solver in LEARNED else None


def default_solver() -> str:
    """The CLI's default ``--solver``: ``anytime`` once a model is shipped in
    :data:`DEFAULT_MODEL_DIR` (it has a ``model.json``), else ``es`` (needs no model)."""
    return "anytime" if (DEFAULT_MODEL_DIR / "model.json").is_file() else "es"
