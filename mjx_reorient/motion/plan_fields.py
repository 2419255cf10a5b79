"""Checked values of a plan file's fields (:mod:`~mjx_reorient.motion.plan`): numbers, arrays
of a shape, unit-quaternion poses; each bad value raises one :class:`~mjx_reorient.errors.InvalidPlan`
line that names the field. Private to the plan modules (:mod:`~.plan`, :mod:`~.check`): the
names keep their underscores."""

from __future__ import annotations

import math
import numbers

import numpy as np

from mjx_reorient.errors import InvalidPlan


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
