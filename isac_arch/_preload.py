"""What the group's fork server imports before it forks an agent process (``multiprocessing``'s forkserver).

An agent whose work imports a library other agents' work imports too declares it (``Agent.shared_imports``: the
arm, the routine loop, the rehearsal and the executive declare NumPy, SciPy's interpolation, Pinocchio and MuJoCo).
The supervisor then starts every agent process by forking it from one server that has imported the framework and
the declared libraries once; each forked process shares that memory with the server and the other processes (copy
on write) instead of holding its own copy. Measured on this 2-core machine under the same load (``isac bench
footprint``, at rest, and after 30 models taught and a command): every process a fresh interpreter 193 / 389 MB;
the framework alone shared 147 / 380 MB; the framework and the declared libraries, only the processes of the
agents that declare them forked 212 / 339 MB; every process forked 189 / 296 MB (kept). So a process whose agents
never use MuJoCo (memory, goal, speech) maps MuJoCo's memory, the server's, without a byte of its own: its agents
import nothing of it.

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


def _preload() -> list[str]:
    hide_gl()
    done = []
    for name in ["isac_arch.agent", *filter(None, os.environ.get(PRELOAD_ENV, "").split(","))]:
        try:
            importlib.import_module(name)
            done.append(name)
        except Exception:  # the agent that needs it imports it itself, and says why it cannot
            pass
    title = os.environ.get(TITLE_ENV)
    if title:
        set_process_title(*title.split(":", 2)[1:])
    gc.freeze()
    return done


#: the modules imported here (in the fork server; empty elsewhere, where this module is only read)
PRELOADED: list[str] = _preload() if os.environ.get(PRELOAD_ENV) is not None else []
