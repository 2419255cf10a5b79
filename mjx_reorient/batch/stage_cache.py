"""Compiled planner stages kept on disk, so that a warm process skips tracing and lowering too.

JAX's persistent compilation cache (:mod:`~mjx_reorient.batch.compile_cache`) skips only XLA's
compile: every new process still traces and lowers each stage, which is most of a warm run of the
carrying stages (issue 18). This cache stores the compiled executable itself
(``jax.experimental.serialize_executable``) under a key of everything the program depends on:
the stage name and argument signature, the planner's settings and joint limits, the checker's
own key (:attr:`~mjx_reorient.batch.backends.CheckFn.key`; checkers without one are never
stored), the device kind, the jax/jaxlib versions and a hash of this package's source files.
Any failure to read or write an entry falls back to compiling, never to a wrong program.

The folder is ``stages/`` inside the compile cache's (:func:`compile_cache.cache_dir`); it is off
when that cache is off, or with ``MJX_REORIENT_STAGE_CACHE=off``.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import re
from pathlib import Path

import jax
import jaxlib
import numpy as np

from mjx_reorient.batch import compile_cache

__all__ = ["ENV", "folder", "supported", "source_hash", "treedef_text", "load", "store"]

ENV = "MJX_REORIENT_STAGE_CACHE"
"""Environment variable: ``off`` (or ``0``, empty) switches the stage cache off."""

_SOURCE: list[str] = []


def folder() -> Path | None:
    """The cache folder, or None when off."""
    v = os.environ.get(ENV)
    if v is not None and v.strip().lower() in ("", "0", "off", "none", "false"):
        return None
    d = compile_cache.cache_dir()
    return None if d is None else Path(d) / "stages"


def supported() -> bool:
    """Whether stages are stored for this process's device: not on a CPU.

    On XLA:CPU an executable that JAX's persistent cache gave back serialises without its
    kernels, and the loaded copy fails at its first run (``NOT_FOUND: Function iota.8_kernel``,
    seen in the test suite); the CPU is not where lowering costs (the MuJoCo C backend is its
    default), so the cache is a GPU one.
    """
    return jax.devices()[0].platform != "cpu"


def source_hash() -> str:
    """SHA-256 of every ``.py`` file of the ``mjx_reorient`` package (once per process)."""
    if not _SOURCE:
        root = Path(__file__).resolve().parents[1]
        h = hashlib.sha256()
        for p in sorted(root.rglob("*.py")):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
        _SOURCE.append(h.hexdigest())
    return _SOURCE[0]


_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")


def _aux_text(aux) -> str:
    """``aux`` (a pytree node's static data) as text that is the same in every process."""
    if isinstance(aux, (tuple, list)):
        return "(" + ",".join(_aux_text(a) for a in aux) + ")"
    arr = aux if isinstance(aux, np.ndarray) else getattr(aux, "array", None)
    if isinstance(arr, np.ndarray):  # e.g. mjx.Model's static arrays, wrapped for hashing
        digest = hashlib.sha256(np.ascontiguousarray(arr).tobytes()).hexdigest()[:16]
        return f"array{arr.shape}{arr.dtype}:{digest}"
    return _ADDRESS.sub("", repr(aux))


def treedef_text(treedef) -> str:
    """A tree structure as text that is the same in every process for the same structure.

    ``str(treedef)`` is not: mjx.Model's static numpy fields print as objects with their memory
    address, so a stage taking the kernel's parameters would get a new key in every process. Here
    every node is its type and its static data, with arrays by content and addresses dropped.
    """
    nd = treedef.node_data()
    if nd is None:
        return "*"
    typ, aux = nd
    kids = ",".join(treedef_text(c) for c in treedef.children())
    return f"{typ.__module__}.{typ.__qualname__}[{_aux_text(aux)}]({kids})"


def entry_key(parts: tuple) -> str:
    """The file name of an entry: a hash of ``parts`` (strings), the versions and the source."""
    dev = jax.devices()[0]
    text = repr(
        (parts, jax.__version__, jaxlib.__version__, dev.platform, dev.device_kind, source_hash())
    )
    return hashlib.sha256(text.encode()).hexdigest()


def load(key: str):
    """The compiled stage stored under ``key``, or None (absent, unreadable, other runtime)."""
    d = folder()
    if d is None or not (d / key).is_file():
        return None
    try:
        from jax.experimental import serialize_executable

        with open(d / key, "rb") as f:
            payload, in_tree, out_tree = pickle.load(f)
        return serialize_executable.deserialize_and_load(payload, in_tree, out_tree)
    except Exception:  # noqa: BLE001 - a bad entry means: compile again
        return None


def store(key: str, compiled) -> bool:
    """Write ``compiled`` under ``key`` (atomically); False when off or it cannot be stored."""
    d = folder()
    if d is None:
        return False
    try:
        from jax.experimental import serialize_executable

        blob = pickle.dumps(serialize_executable.serialize(compiled))
        d.mkdir(parents=True, exist_ok=True)
        tmp = d / f".{key}.{os.getpid()}.tmp"
        tmp.write_bytes(blob)
        os.replace(tmp, d / key)
        return True
    except Exception:  # noqa: BLE001 - e.g. a program with host callbacks: not stored
        return False
