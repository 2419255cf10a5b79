"""Ctrl-C during a search: remembered even where a C++ callback swallows the exception.

The anytime solver ends with the best plan so far on ``KeyboardInterrupt``. Python raises it at the
next bytecode of the main thread, and that can fall inside a Python callback that C++ calls (OMPL's
state-validity check). There the bindings turn the exception into a failed check, the planner
goes on, and the interrupt is lost. :func:`interrupt_flag` therefore wraps the SIGINT handler for
the duration of a search: the handler first sets ``search.interrupted``, then raises as before.
The search tests the flag before each chain (:meth:`~mjx_reorient.search.anytime.Search.try_chain`).
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["interrupt_flag"]


@contextlib.contextmanager
def interrupt_flag(search):
    """While active, SIGINT sets ``search.interrupted = True`` before the previous handler runs
    (Python's default raises ``KeyboardInterrupt``). No-op off the main thread or when SIGINT is
    ignored or left to the operating system."""
    prev = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or not callable(prev):
        yield
        return

    def handler(signum, frame):
        search.interrupted = True
        prev(signum, frame)

    signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, prev)
