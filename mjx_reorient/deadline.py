"""Deadlines of the solvers: :class:`OutOfTime` and the checks between units of work.

A deadline is a ``time.perf_counter()`` value (None: none). The solvers pass theirs explicitly
where they call their own steps; code that sits behind a fixed interface (the grasp planner's
``object_grasps``) reads the one set around it by :func:`bounded` instead, so the interface does
not change. :func:`check` raises :class:`OutOfTime` once the earlier of its argument and the
surrounding :func:`bounded` deadline has passed; outside any :func:`bounded` block it tests only
its argument, so code that never sets a deadline behaves as it did.

An interrupted computation returns nothing: the caller catches :class:`OutOfTime` and reports the
budget as spent (no partial result is cached).
"""

from __future__ import annotations

import contextlib
import contextvars
import time

__all__ = ["OutOfTime", "bounded", "check", "current"]


class OutOfTime(Exception):
    """The deadline passed before the next unit of work (internal to the solvers)."""


_CURRENT: contextvars.ContextVar[float | None] = contextvars.ContextVar(
    "mjx_reorient_deadline", default=None
)


def current(deadline: float | None = None) -> float | None:
    """The earlier of ``deadline`` and the one set by the enclosing :func:`bounded` (None if
    neither is set)."""
    outer = _CURRENT.get()
    if outer is None:
        return deadline
    return outer if deadline is None else min(outer, deadline)


def check(deadline: float | None = None) -> None:
    """Raise :class:`OutOfTime` when :func:`current` ``(deadline)`` has passed."""
    d = current(deadline)
    if d is not None and time.perf_counter() > d:
        raise OutOfTime


@contextlib.contextmanager
def bounded(deadline: float | None):
    """Within the block, :func:`check` also tests ``deadline`` (the earlier one wins when blocks
    nest); None leaves the enclosing deadline as it is."""
    token = _CURRENT.set(current(deadline))
    try:
        yield
    finally:
        _CURRENT.reset(token)
