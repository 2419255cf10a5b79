"""On-disk caches of slow, deterministic results (convex decompositions, object grasps).

One directory holds them all: ``$MJX_REORIENT_CACHE``, else ``$XDG_CACHE_HOME/mjx_reorient``, else
``~/.cache/mjx_reorient``; ``MJX_REORIENT_CACHE=off`` disables reading and writing. Entries are
``.npz`` files named by a hash of everything that determines them, written atomically (a
concurrent reader sees the old file or the new one). A missing, unreadable or corrupt entry reads
as None, and an unwritable directory is skipped: a cache only ever costs or saves time.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["ENV", "cache_dir", "enabled", "read_npz", "write_npz"]

ENV = "MJX_REORIENT_CACHE"
"""Environment variable naming the cache directory (``off`` disables the caches)."""


def enabled() -> bool:
    """False when ``$MJX_REORIENT_CACHE`` is ``off``."""
    return os.environ.get(ENV, "").strip().lower() != "off"


def cache_dir() -> Path:
    """Directory of the on-disk caches (``$MJX_REORIENT_CACHE`` overrides the default)."""
    env = os.environ.get(ENV)
    if env and env.strip().lower() != "off":
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "mjx_reorient"


def read_npz(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray] | None:
    """The arrays ``keys`` of the entry at ``path``, or None if it is absent or unreadable."""
    if not enabled():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: np.asarray(z[k]) for k in keys}
    except (OSError, KeyError, ValueError, EOFError):
        return None


def write_npz(path: Path, **arrays: np.ndarray) -> None:
    """Write ``arrays`` to ``path`` atomically (tmp + rename); errors are ignored."""
    if not enabled():
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except OSError:
        pass
