"""Offscreen rendering of a body from one of its cameras to PNG (``mujoco.Renderer``, headless).

``marks_mm`` (strokes in the surface's mm, as a skill's observer keeps them) are drawn on the surface as thin dark
capsules added to the scene's geoms after ``update_scene`` (``mujoco.mjv_initGeom`` / ``mjv_connector``): visual
only, the physics never sees them.

``MUJOCO_GL`` is set to ``osmesa`` when unset, before MuJoCo is imported here; if MuJoCo
was already imported by then with another backend, that backend is used (set the variable
in the environment of the process to be sure). In an agent's process, where MuJoCo was imported with its
OpenGL hidden (:mod:`isac_arch.body.gl`), the first picture loads it.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")

from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from collections.abc import Sequence  # noqa: E402

from numpy.typing import ArrayLike, NDArray  # noqa: E402

from .gl import ensure_gl  # noqa: E402
from .physics import BodyPhysics  # noqa: E402

__all__ = ["MARK_RGBA", "render_frame", "render_png"]

#: the colour of a mark in a render (RGBA), and its width (mm): a 0.5 mm tool's trace drawn 1 mm wide, or a camera
#: half a metre away shows no more than a pixel of it
MARK_RGBA = (0.02, 0.02, 0.08, 1.0)
MARK_WIDTH_MM = 1.0
_MARK_LIFT_MM = 0.3  # above the surface, so the surface's geom does not hide it

_ERR_CAMERA = "camera {got!r} is not one of the body {body!r}'s cameras; expected one of {expected}."


def _add_marks(scene: mujoco.MjvScene, physics: BodyPhysics, marks_mm: Sequence[ArrayLike],
             surface: str | None) -> int:
    """Each stroke's segments as capsules in ``scene`` (as many as it has room for, evenly thinned); their count."""
    strokes = [np.atleast_2d(np.asarray(s, float))[:, :2] for s in marks_mm if len(s)]
    room = scene.maxgeom - scene.ngeom
    n_seg = sum(max(len(s) - 1, 1) for s in strokes)
    if not strokes or room <= 0:
        return 0
    step = max(1, int(np.ceil(n_seg / room)))
    width_m = MARK_WIDTH_MM / 1000.0
    added = 0
    for s in strokes:
        keep = s[::step] if len(s) > 2 * step else s
        if len(keep) and not np.array_equal(keep[-1], s[-1]):
            keep = np.vstack([keep, s[-1:]])
        if len(keep) == 1:  # a dot
            keep = np.vstack([keep, keep + 1e-3])
        world = physics.surface_to_world(np.c_[keep, np.full(len(keep), _MARK_LIFT_MM)], surface)
        for a, b in zip(world[:-1], world[1:]):
            if scene.ngeom >= scene.maxgeom:
                return added
            g = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                                np.asarray(MARK_RGBA, np.float32))
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, width_m / 2, a, b)
            g.category = mujoco.mjtCatBit.mjCAT_DECOR
            g.specular, g.shininess, g.reflectance, g.emission = 0.0, 0.0, 0.0, 0.0  # matt marks, no highlight
            scene.ngeom += 1
            added += 1
    return added


def render_frame(physics: BodyPhysics, *, camera: str | None = None, width: int = 640, height: int = 480,
                 marks_mm: Sequence[ArrayLike] = (), surface: str | None = None) -> NDArray[np.uint8]:
    """Render the current state from ``camera`` (default: the body's first), RGB array of shape (height, width, 3).

    ``marks_mm``: strokes (each (n, 2) in the surface's mm, x and y along it) drawn on ``surface`` (default: the
    body's default surface), as a skill's observer keeps what the tool left there."""
    names = physics.spec.cameras
    camera = camera or names[0]
    if camera not in names:
        raise ValueError(_ERR_CAMERA.format(got=camera, body=physics.spec.name, expected=list(names)))
    ensure_gl()
    renderer = mujoco.Renderer(physics.model, height=height, width=width, max_geom=20_000)
    try:
        renderer.update_scene(physics.data, camera=camera)
        if len(marks_mm):
            _add_marks(renderer.scene, physics, marks_mm, surface)
        return renderer.render().copy()
    finally:
        renderer.close()


def render_png(
    physics: BodyPhysics, path: str | Path, *, camera: str | None = None, width: int = 640, height: int = 480,
    marks_mm: Sequence[ArrayLike] = (), surface: str | None = None,
) -> Path:
    """Render the current state (with ``marks_mm`` on the surface, see :func:`render_frame`) to a PNG file and
    return its path."""
    import cv2

    rgb = render_frame(physics, camera=camera, width=width, height=height, marks_mm=marks_mm, surface=surface)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"cv2.imwrite could not write {p}; check that the folder exists and is writable.")
    return p
