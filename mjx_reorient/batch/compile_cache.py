"""JAX's persistent compilation cache, on by default for the batched planner and its kernel.

Compiling the planner's stages takes most of a cold GPU run (88 s of 178 s in issue 10); with the
cache a second process loads them from disk. The cache lives in ``~/.cache/mjx_reorient/jax``;
the environment variable :data:`ENV` overrides the folder, and ``off`` (or ``0``, empty)
switches it off. JAX's own ``JAX_COMPILATION_CACHE_DIR``, when set, wins. :func:`enable` must
run before the first compilation of the process; the planner's modules call it on import.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

__all__ = ["ENV", "DEFAULT_DIR", "enable", "cache_dir"]

ENV = "MJX_REORIENT_JAX_CACHE"
"""Environment variable: the cache folder, or ``off`` / ``0`` / empty to switch it off."""
DEFAULT_DIR = Path.home() / ".cache" / "mjx_reorient" / "jax"
"""The cache folder when neither :data:`ENV` nor ``JAX_COMPILATION_CACHE_DIR`` is set."""

_done: list[str | None] = []


def cache_dir() -> str | None:
    """The folder :func:`enable` uses, or None when the cache is off."""
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return os.environ["JAX_COMPILATION_CACHE_DIR"]
    v = os.environ.get(ENV)
    if v is not None and v.strip().lower() in ("", "0", "off", "none", "false"):
        return None
    return str(Path(v).expanduser()) if v else str(DEFAULT_DIR)


def enable() -> str | None:
    """Switch the persistent cache on (once per process); returns its folder or None."""
    if _done:
        return _done[0]
    d = cache_dir()
    if d is not None:
        try:
            Path(d).mkdir(parents=True, exist_ok=True)
        except OSError:
            d = None  # an unwritable home: compile without a cache rather than fail
    if d is not None:
        jax.config.update("jax_compilation_cache_dir", d)
        # Cache every stage that took a second to compile (the planner's are 1-30 s each).
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    _done.append(d)
    return d
