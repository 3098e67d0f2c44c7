"""What the group's fork server imports before it forks an agent process (``multiprocessing``'s forkserver).

The supervisor starts every agent process by forking it from one server (``supervisor.fork_server``) that has
imported the framework once (NumPy, pydantic, Zenoh's binding, the agent loop: ``isac_arch.agent``), so that each
process shares that memory with the server and the others (copy on write) instead of holding its own copy, and
starts without importing it again. With ``supervisor.fork_server_preload = "shared"`` the server also imports every
library the agents declare as ``Agent.shared_imports`` (the arm, the routine loop, the rehearsal and the executive:
NumPy, SciPy's interpolation, Pinocchio, MuJoCo), shared after work too, but mapped by every process from the start.
Measured alone on this 2-core machine (``isac bench footprint --taught 100``, at rest / after 100 models taught /
ready warm p50; the next two with ``MALLOC_ARENA_MAX=2``): fresh interpreters (the code before) 236 / 527 MB / 2.20 s; the
framework (default) 180 / 473 MB / 1.75 s; shared 272 / 408 MB / 2.87 s; the default without the arena limit (as
shipped) 184 / 489 MB / 1.84 s.

The server is a fresh interpreter (never a fork of the supervisor, whose Zenoh runs threads), single-threaded
(BLAS at one thread, no Zenoh session); this module is imported there, once: MuJoCo's OpenGL hidden first
(:func:`isac_arch.body.gl.hide_gl`; the supervisor's module, which this one imports, imports no MuJoCo), then the
framework and the modules named in ``$ISAC_PRELOAD`` (:data:`isac_arch.supervisor.PRELOAD_ENV`), then
``gc.freeze()``, so that the collector never writes to the shared objects' headers (which would copy that memory
into every process). A module that fails to import is left to the agent that needs it (its error is raised there).
"""

from __future__ import annotations

import gc
import importlib
import os

from .body.gl import hide_gl
from .supervisor import PRELOAD_ENV, TITLE_ENV, set_process_title


def _preload() -> None:
    hide_gl()
    for name in ["isac_arch.agent", *filter(None, os.environ.get(PRELOAD_ENV, "").split(","))]:
        try:
            importlib.import_module(name)
        except Exception:  # the agent that needs it imports it itself, and says why it cannot
            pass
    title = os.environ.get(TITLE_ENV)
    if title:
        set_process_title(*title.split(":", 2)[1:])
    gc.freeze()


if os.environ.get(PRELOAD_ENV) is not None:  # in the fork server (elsewhere this module is only read)
    _preload()
