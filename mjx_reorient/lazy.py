"""Imports that would otherwise pull in JAX where it is not needed (start-up time of the CPU solver).

``mink`` imports ``qpsolvers``, whose solver registry does ``import jax.numpy`` before it finds
that ``jaxopt`` (its JAX OSQP backend) is not installed; that alone costs about 1-4 s on the
project's CPU machine. When ``jaxopt`` is absent the backend cannot load anyway, so
:func:`import_mink` marks that one module as missing first: qpsolvers then skips it (it catches
the ImportError), keeps ``daqp``, and JAX is not imported.
"""

from __future__ import annotations

import importlib.util
import sys

__all__ = ["import_mink"]

_QP_JAX_BACKEND = "qpsolvers.solvers.jaxopt_osqp_"


def import_mink():
    """The ``mink`` module, imported without JAX when ``jaxopt`` is not installed."""
    if "qpsolvers" not in sys.modules and importlib.util.find_spec("jaxopt") is None:
        sys.modules.setdefault(_QP_JAX_BACKEND, None)
    import mink

    return mink
