"""XLA settings that must be made before JAX is imported.

On a CPU, MJX compiles and runs about 100x faster with XLA's fusion emitters off
(``--xla_cpu_use_fusion_emitters=false``, see LEADS.md); jaxlib 0.11 and later no longer know
the flag and abort on it, so it is only set for older jaxlib. Import this module (it has no JAX
import of its own) before anything imports ``jax``.
"""

from __future__ import annotations

import os
from importlib.metadata import PackageNotFoundError, version

__all__ = ["configure"]

_FLAG = "--xla_cpu_use_fusion_emitters=false"


def configure() -> None:
    """Add the CPU fusion flag to ``XLA_FLAGS`` when the installed jaxlib understands it."""
    try:
        major_minor = tuple(int(v) for v in version("jaxlib").split(".")[:2])
    except (PackageNotFoundError, ValueError):
        return
    if major_minor < (0, 11) and _FLAG.split("=")[0] not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + _FLAG).strip()


configure()
