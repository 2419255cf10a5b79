"""Start-up: the CLI and the CPU solver import no JAX; the overview lists every command."""

from __future__ import annotations

import subprocess
import sys

CHECK = """
import sys
import mjx_reorient.cli.main, mjx_reorient.search.anytime, mjx_reorient.search.esce
import mjx_reorient.search.batch, mjx_reorient.learn.infer, mjx_reorient.motion.ik
from mjx_reorient.lazy import import_mink
import_mink()
print(sorted(m for m in ("jax", "jaxlib", "flax", "optax") if m in sys.modules))
"""


def test_solver_imports_no_jax():
    out = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_solve_path_imports_no_jax_and_no_opengl():
    code = (
        "import sys; from mjx_reorient.cli.main import main, build_parser; "
        "build_parser('solve'); build_parser('solve-batch'); "
        "print([m for m in ('jax', 'OpenGL') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_overview_lists_the_registered_commands():
    """`mjx-reorient --help` shows placeholders; each names a command some module registers."""
    from mjx_reorient.cli.main import build_parser

    def commands(parser):
        sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
        return set(sub.choices)

    assert commands(build_parser("")) <= commands(build_parser(None))
    assert {"solve", "solve-batch", "check"} <= commands(build_parser(""))
