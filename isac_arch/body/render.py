"""Offscreen rendering of a body from one of its cameras to PNG (``mujoco.Renderer``, headless).

``MUJOCO_GL`` is set to ``osmesa`` when unset, before MuJoCo is imported here; if MuJoCo
was already imported by then with another backend, that backend is used (set the variable
in the environment of the process to be sure).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")

from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from .physics import BodyPhysics  # noqa: E402

__all__ = ["render_frame", "render_png"]

_ERR_CAMERA = "camera {got!r} is not one of the body {body!r}'s cameras; expected one of {expected}."


def render_frame(physics: BodyPhysics, *, camera: str | None = None, width: int = 640,
                 height: int = 480) -> NDArray[np.uint8]:
    """Render the current state from ``camera`` (default: the body's first), RGB array of shape (height, width, 3)."""
    names = physics.spec.cameras
    camera = camera or names[0]
    if camera not in names:
        raise ValueError(_ERR_CAMERA.format(got=camera, body=physics.spec.name, expected=list(names)))
    renderer = mujoco.Renderer(physics.model, height=height, width=width)
    try:
        renderer.update_scene(physics.data, camera=camera)
        return renderer.render().copy()
    finally:
        renderer.close()


def render_png(
    physics: BodyPhysics, path: str | Path, *, camera: str | None = None, width: int = 640, height: int = 480
) -> Path:
    """Render the current state to a PNG file and return its path."""
    import cv2

    rgb = render_frame(physics, camera=camera, width=width, height=height)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"cv2.imwrite could not write {p}; check that the folder exists and is writable.")
    return p
