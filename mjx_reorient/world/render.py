"""Offscreen rendering of scenes to PNG (MuJoCo's renderer on OSMesa or EGL)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mjx_reorient.errors import ReorientError

__all__ = ["render_png", "RenderError"]


class RenderError(ReorientError):
    """No OpenGL context could be made (install libosmesa6, or set MUJOCO_GL=egl on a GPU)."""


def render_png(
    model, data, path: str | Path, width: int = 960, height: int = 720, camera: str = "overview"
) -> Path:
    """Render ``data``'s state from ``camera`` and save it as a PNG.

    Args:
        model: ``MjModel`` (its offscreen buffer must be at least ``width`` x ``height``).
        data: ``MjData`` after ``mj_forward``.
        path: output file.
        width, height: image size in pixels.
        camera: camera name in the model.
    """
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    import mujoco
    from PIL import Image

    width = min(width, int(model.vis.global_.offwidth))
    height = min(height, int(model.vis.global_.offheight))
    try:
        renderer = mujoco.Renderer(model, height=height, width=width)
    except Exception as e:  # GL libraries missing or no display: one clear line for the user
        raise RenderError(
            f"cannot create an OpenGL context with MUJOCO_GL={os.environ['MUJOCO_GL']} ({type(e).__name__}: {e}); "
            "install libosmesa6 (apt-get install libosmesa6) or use MUJOCO_GL=egl on a GPU machine"
        ) from None
    try:
        renderer.update_scene(data, camera=camera)
        img = np.asarray(renderer.render())
    finally:
        renderer.close()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(path)
    return path
