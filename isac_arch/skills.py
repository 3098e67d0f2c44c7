"""Skills: procedural-memory entries that plug in from installed packages.

A skill is a class registered under the entry-point group ``isac_arch.skills`` (in its package's
``pyproject.toml``: ``[project.entry-points."isac_arch.skills"] myskill = "my_pkg.skill:MySkill"``). It
declares its name, the lexicon entries it handles, how it learns a behaviour model from an episode, how it
plans from a model, how it judges a rehearsal, and the schema of what it stores in procedural memory.
The core never imports a skill by name: it discovers them here. See ``docs/writing-a-skill.md``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel

__all__ = [
    "ENTRY_POINT_GROUP",
    "Episode",
    "Learned",
    "StoredModel",
    "Goal",
    "Plan",
    "Rehearsal",
    "Verdict",
    "Skill",
    "SkillError",
    "discover_skills",
    "merged_lexicon",
]

ENTRY_POINT_GROUP = "isac_arch.skills"
log = logging.getLogger("isac.skills")


class SkillError(RuntimeError):
    """A skill could not do what was asked; the message is meant for the person who asked."""


@dataclass
class Episode:
    """An episode from episodic LTM: a demonstration the robot perceived (or an execution).

    ``arrays["theta"]`` is the paper's theta_s: array of shape (N, 7), six joint angles (rad) and time (s);
    ``arrays["contact"]`` (N,) bool and ``arrays["force"]`` (N,) float come from the force percepts.
    Nothing else about the movement is given to a skill.
    """

    id: str
    kind: str
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]


@dataclass
class Learned:
    """What a skill learned from one episode: a behaviour model, labelled with its meaning or not."""

    label: str | None
    confidence: float
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]
    evidence: dict[str, Any] = field(default_factory=dict)
    figures: dict[str, bytes] = field(default_factory=dict)  # name -> PNG bytes


@dataclass
class StoredModel:
    """A behaviour model as procedural LTM returns it."""

    id: str
    label: str | None
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]


@dataclass
class Goal:
    """One step of a parsed command: an action on an object, with modifiers (``{"size_mm": 30}``)."""

    action: str
    object: str
    modifiers: dict[str, Any] = field(default_factory=dict)
    words: str = ""


@dataclass
class Plan:
    """What the arm should do: a trajectory sampled in time.

    ``t`` (M,) s from the start; ``q`` (M, 6) joint references (rad); ``tip`` (M, 3) tool-tip targets in the
    world frame (m) that the routine loop's tracker follows; ``pen_down`` (M,) bool, where the tool should
    touch the work surface; ``force`` (M, 3), optional, the force (N, world frame) the tool should exert on
    the surface, which the tracker adds as torque feed-forward (J^T f). ``meta`` is the skill's, passed back
    to :meth:`Skill.assess`.
    """

    t: np.ndarray
    q: np.ndarray
    tip: np.ndarray
    pen_down: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)
    force: np.ndarray | None = None


@dataclass
class Rehearsal:
    """The outcome of running a plan in a private copy of the simulation."""

    t: np.ndarray
    q: np.ndarray
    tip: np.ndarray
    contact: np.ndarray
    ink: list[np.ndarray]  # strokes, each (K, 2) mm on the page
    problems: list[str]


@dataclass
class Verdict:
    ok: bool
    reason: str = ""
    data: dict[str, Any] = field(default_factory=dict)


class Skill:
    """Base class of a skill. Override the class attributes and the methods below."""

    #: unique name, e.g. "writing"
    name: ClassVar[str] = ""
    version: ClassVar[str] = "0"
    description: ClassVar[str] = ""
    #: the lexicon entries it handles: category -> canonical entry -> words that mean it, e.g.
    #: ``{"action": {"write": ["write", "draw"]}, "object": {"6": ["six", "6"]}}``
    lexicon: ClassVar[dict[str, dict[str, list[str]]]] = {}
    #: the episode kinds it learns from
    episode_kinds: ClassVar[tuple[str, ...]] = ("demonstration",)
    #: the schema of the ``meta`` it stores with a behaviour model in procedural memory
    model_schema: ClassVar[type[BaseModel] | None] = None

    def __init__(self, config: dict[str, Any] | None = None):
        self.config = dict(config or {})

    # learning stage -----------------------------------------------------------------------------------
    def learn(self, episode: Episode) -> Learned:
        raise NotImplementedError(f"skill {self.name!r} does not learn")

    # generation stage ---------------------------------------------------------------------------------
    def expand(self, goal: Goal) -> list[str]:
        """The labels of the behaviour models a goal needs, in order (default: the object itself)."""
        return [goal.object]

    def plan(self, goal: Goal, models: list[StoredModel], context: dict[str, Any]) -> Plan:
        raise NotImplementedError(f"skill {self.name!r} does not plan")

    def assess(self, goal: Goal, plan: Plan, rehearsal: Rehearsal) -> Verdict:
        """Judge a rehearsal (before the arm moves) or an execution (after): default, no problems."""
        return Verdict(ok=not rehearsal.problems, reason="; ".join(rehearsal.problems))

    @classmethod
    def describe(cls) -> dict[str, Any]:
        return {
            "name": cls.name,
            "version": cls.version,
            "description": cls.description,
            "lexicon": cls.lexicon,
            "episode_kinds": list(cls.episode_kinds),
            "model_schema": cls.model_schema.model_json_schema() if cls.model_schema else None,
        }


def discover_skills() -> dict[str, type[Skill]]:
    """Every installed skill, by name; a broken one is logged and skipped, not fatal."""
    found: dict[str, type[Skill]] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            cls = ep.load()
        except Exception as exc:
            log.error("skill entry point %s = %s cannot be loaded: %s", ep.name, ep.value, exc)
            continue
        if not (isinstance(cls, type) and issubclass(cls, Skill)):
            log.error("skill entry point %s = %s is not an isac_arch.skills.Skill subclass", ep.name, ep.value)
            continue
        if not cls.name:
            log.error("skill %s has no name", ep.value)
            continue
        if cls.name in found:
            log.error("two skills are named %r (%s, %s): keeping the first", cls.name,
                      found[cls.name].__module__, cls.__module__)
            continue
        found[cls.name] = cls
    return found


def merged_lexicon(core: dict[str, dict[str, list[str]]],
                   skills: dict[str, type[Skill]]) -> dict[str, list[dict[str, Any]]]:
    """word -> its meanings ``{"category", "entry", "skill"}``, from the config's lexicon and every skill's.

    A word may mean different things to different skills ("six" to writing, "six" to counting); the
    action's skill picks the meaning of its objects.
    """
    words: dict[str, list[dict[str, Any]]] = {}

    def add(w: str, meaning: dict[str, Any]) -> None:
        lst = words.setdefault(w.lower(), [])
        if meaning not in lst:
            lst.append(meaning)

    for cat, entries in core.items():
        for canon, ws in entries.items():
            for w in ws:
                add(w, {"category": cat, "entry": canon, "skill": None})
    for sname, cls in skills.items():
        for cat, entries in cls.lexicon.items():
            for canon, ws in entries.items():
                for w in ws:
                    add(w, {"category": cat, "entry": canon, "skill": sname})
    return words
