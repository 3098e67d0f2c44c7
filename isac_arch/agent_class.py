"""An agent's class from the ``module`` of its config (``'package.module:Class'``), below the framework.

What is checked of an agent before any process is spawned reads its class's declarations: its parameters
(:func:`isac_arch.params.check_agents`) and the router's access control
(:func:`isac_arch.credential.access_control`). They load the class here, not from :mod:`isac_arch.agent`:
the framework imports the blackboard, which logs in with the credential, and the configuration checks the
parameters, so an import of the framework from either would close a ring. :class:`AgentBase` is what tells
an agent's class here; :class:`isac_arch.agent.Agent` is its subclass (subclass that one).
"""

from __future__ import annotations

import importlib
from typing import ClassVar

__all__ = ["AgentBase", "load_agent_class"]


class AgentBase:
    """The base of :class:`isac_arch.agent.Agent`, which gives these declarations their defaults."""

    role: ClassVar[str]
    reads: ClassVar[tuple[str, ...]]
    writes: ClassVar[tuple[str, ...]]
    serves: ClassVar[tuple[str, ...]]


def load_agent_class(module: str) -> type[AgentBase]:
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
