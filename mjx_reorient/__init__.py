"""mjx_reorient: learning-based anytime prioritized planning of object reorientation on MuJoCo."""

from mjx_reorient.errors import ReorientError

__version__ = "0.1.0"

__all__ = ["ReorientError", "__version__"]
