"""Test-session setup: the CPU XLA flag is set before any test module imports JAX."""

import mjx_reorient.xla_flags  # noqa: F401
