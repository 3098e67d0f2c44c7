"""MuJoCo's OpenGL, loaded only by a process that draws a picture.

MuJoCo picks its OpenGL backend when it is first imported (``MUJOCO_GL``) and loads it there and then: with
OSMesa, libOSMesa and its LLVM, 64 MB in every process that imports MuJoCo, though only the arm's renderer ever
draws. An agent process hides it before anything imports MuJoCo (:func:`hide_gl`, called by the supervisor's
process entry), and :func:`ensure_gl` loads it at the first picture (:mod:`isac_arch.body.render` calls it),
with the backend the environment had asked for. Code of an agent's own that makes a ``mujoco.Renderer``
calls :func:`ensure_gl` first.

Nothing here imports MuJoCo at import time: the supervisor imports this module.
"""

from __future__ import annotations

import importlib
import os

__all__ = ["hide_gl", "ensure_gl"]

#: where :func:`hide_gl` keeps the backend the environment asked for (osmesa when it asked for none)
ASKED_ENV = "ISAC_MUJOCO_GL"
_OFF = ("disable", "disabled", "off", "false", "0")


def hide_gl() -> None:
    """Have MuJoCo load no OpenGL when this process imports it; :func:`ensure_gl` loads it later. A backend
    switched off by the environment stays off."""
    asked = os.environ.get("MUJOCO_GL", "").strip().lower()
    if asked in _OFF and ASKED_ENV not in os.environ:
        return
    os.environ.setdefault(ASKED_ENV, asked or "osmesa")
    os.environ["MUJOCO_GL"] = "disable"


def ensure_gl() -> None:
    """MuJoCo's OpenGL backend, loaded now if :func:`hide_gl` had it hidden at MuJoCo's import (MuJoCo's own
    module that picks it is run again with the backend asked for); nothing when it is loaded already."""
    import mujoco
    from mujoco.rendering.classic import gl_context

    if getattr(gl_context, "GLContext", None) is not None:
        return
    asked = os.environ.get(ASKED_ENV, "")
    if not asked or asked in _OFF:  # switched off by the environment: mujoco.Renderer says so
        return
    os.environ["MUJOCO_GL"] = asked
    importlib.reload(gl_context)
    if getattr(gl_context, "GLContext", None) is not None:
        mujoco.GLContext = gl_context.GLContext
