"""An agent's class from the ``module`` of its config (``'package.module:Class'``), below the framework.

What is checked of an agent before any process is spawned reads its class's declarations: its parameters
(:func:`isac_arch.params.check_agents`) and the router's access control
(:func:`isac_arch.credential.access_control`). They load the class here, not from :mod:`isac_arch.agent`:
the framework imports the blackboard, which logs in with the credential, and the configuration checks the
parameters, so an import of the framework from either would close a ring. :class:`AgentBase` is what tells
an agent's class here; :class:`isac_arch.agent.Agent` is its subclass (subclass that one).

The supervisor must not carry what its agents carry (MuJoCo, Pinocchio, SciPy...): it has the classes
imported and checked in a short-lived child process (:func:`isac_arch.params.describe_agents`), which sends back
each class's declarations, and it registers them here: :func:`load_agent_class` then answers the supervisor's
checks with a *described* class (the declarations only, :func:`described`) instead of importing the module.
"""

from __future__ import annotations

import importlib
from typing import Any, ClassVar

__all__ = ["AgentBase", "load_agent_class", "import_agent_class", "declaration", "described", "register_described"]


class AgentBase:
    """The base of :class:`isac_arch.agent.Agent`, which gives these declarations their defaults."""

    role: ClassVar[str]
    reads: ClassVar[tuple[str, ...]]
    writes: ClassVar[tuple[str, ...]]
    serves: ClassVar[tuple[str, ...]]
    #: the libraries this agent's work imports that other agents' work imports too (``"numpy"``, ``"mujoco"``...):
    #: its process is forked from the group's fork server, which has them imported, and shares that memory with
    #: the other processes forked from it (:mod:`isac_arch._preload`); empty: a fresh interpreter of its own
    shared_imports: ClassVar[tuple[str, ...]] = ()
    #: the names of the events it publishes (``event/<name>``), when ``writes`` has ``"event"``: its login may
    #: publish those and no other (the router's access control), and an envelope claiming its name on another
    #: event is dropped; None: any event name (a class that does not say)
    events: ClassVar[tuple[str, ...] | None] = None


#: module -> its class as described by a child process (see describe_agents): the declarations, no code
_DESCRIBED: dict[str, type[AgentBase]] = {}


def load_agent_class(module: str) -> type[AgentBase]:
    """The class of ``module``: as described (:func:`describe_agents`) in a process that had it described,
    else imported (:func:`import_agent_class`)."""
    if module in _DESCRIBED:
        return _DESCRIBED[module]
    return import_agent_class(module)


def import_agent_class(module: str) -> type[AgentBase]:
    """The class of ``module``, imported (never a described stand-in)."""
    mod_name, _, cls_name = module.partition(":")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ImportError(f"agent module {mod_name!r} cannot be imported: {exc}") from exc
    try:
        cls = getattr(mod, cls_name)
    except AttributeError:
        raise ImportError(f"agent module {mod_name!r} has no class {cls_name!r}") from None
    if not (isinstance(cls, type) and issubclass(cls, AgentBase)):
        raise TypeError(f"{module} is not an isac_arch Agent subclass")
    return cls


def declaration(cls: type[AgentBase]) -> dict[str, Any]:
    """What a class declares (role, reads, writes, serves, shared imports, events), as JSON: what
    :func:`described` reads."""
    return {"role": getattr(cls, "role", ""), "reads": list(cls.reads), "writes": list(cls.writes),
            "serves": list(cls.serves), "shared_imports": list(getattr(cls, "shared_imports", ())),
            "events": None if getattr(cls, "events", None) is None else list(cls.events)}


def described(module: str, decl: dict[str, Any]) -> type[AgentBase]:
    """A stand-in class for ``module``: its declarations (:func:`declaration`), nothing to run."""
    cls_name = module.partition(":")[2] or "Agent"
    return type(cls_name, (AgentBase,), {"role": str(decl.get("role", "")), "reads": tuple(decl["reads"]),
                                         "writes": tuple(decl["writes"]), "serves": tuple(decl["serves"]),
                                         "shared_imports": tuple(decl.get("shared_imports", ())),
                                         "events": None if decl.get("events") is None else tuple(decl["events"]),
                                         "described": True, "__module__": module.partition(":")[0]})


def register_described(classes: dict[str, type[AgentBase]]) -> None:
    """From now on :func:`load_agent_class` answers these modules with these described classes."""
    _DESCRIBED.update(classes)
