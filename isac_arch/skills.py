"""Skills: procedural-memory entries that plug in from installed packages.

A skill is a class registered under the entry-point group ``isac_arch.skills`` (in its package's
``pyproject.toml``: ``[project.entry-points."isac_arch.skills"] myskill = "my_pkg.skill:MySkill"``). It
declares its name, the lexicon entries it handles, how it learns a behaviour model from an episode, how it
plans from a model, how it judges a rehearsal and an execution (its *outcome*), and the schema of what it
stores in procedural memory.

Two more extension points go with skills, each an entry-point group of its own:

- ``isac_arch.teachers``: a :class:`Teacher` makes the path a (simulated) person drags the arm along in a
  kinesthetic demonstration of the skill (``isac teach``); the actuator replays it, one control step at a
  time, with its safety checks on; the encoder records what the joints did.
- ``isac_arch.observers``: an :class:`Observer` watches the physics every control step (what a tool leaves
  on a surface, an object's pose) and is read through the actuator (``actuator.query observe``) and in rehearsal.

The core never imports a skill by name: it discovers them here. See ``docs/writing-a-skill.md``.
"""

from __future__ import annotations

import functools
import importlib
import logging
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel

from .body.spec import BodySpec

if TYPE_CHECKING:  # the MuJoCo side is loaded by who runs it, not by whoever reads a skill's lexicon
    from .body.physics import BodyPhysics

__all__ = [
    "ENTRY_POINT_GROUP",
    "Episode",
    "Learned",
    "StoredModel",
    "Goal",
    "Plan",
    "Rehearsal",
    "Verdict",
    "Execution",
    "Outcome",
    "ObserverAction",
    "MEMORY_HOOK",
    "MemoryModel",
    "MemoryView",
    "LtmMemoryView",
    "Skill",
    "SkillError",
    "TeachingPath",
    "Teacher",
    "Observer",
    "ObserverContext",
    "discover_skills",
    "discover_teachers",
    "discover_observers",
    "merged_lexicon",
    "phrase_reader",
]

ENTRY_POINT_GROUP = "isac_arch.skills"
TEACHERS_GROUP = "isac_arch.teachers"
OBSERVERS_GROUP = "isac_arch.observers"
log = logging.getLogger("isac.skills")


class SkillError(RuntimeError):
    """A skill could not do what was asked; the message is meant for the person who asked."""


@dataclass
class Episode:
    """An episode from episodic LTM: a demonstration the robot perceived (or an execution).

    ``arrays["theta"]`` is the article's theta_s: array of shape (N, n_joints + 1), the body's joint angles (rad)
    and time (s) (N x 7 on the six joints of the ISAC arm);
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

    ``t`` (M,) s from the start; ``q`` (M, n_joints) joint references (rad); ``tip`` (M, 3) tool-tip targets in the
    world frame (m) that the routine loop's tracker follows; ``tool_contact`` (M,) bool, where the tool should
    touch the work surface; ``force`` (M, 3), optional, the force (N, world frame) the tool should exert on
    the surface, which the tracker adds as torque feed-forward (J^T f). ``meta`` is the skill's, passed back
    to :meth:`Skill.assess`.
    """

    t: np.ndarray
    q: np.ndarray
    tip: np.ndarray
    tool_contact: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)
    force: np.ndarray | None = None
    #: observer operations the executive runs once the rehearsal has passed, before the arm moves (e.g. take
    #: a new sheet: the page observer saves the old one and clears); their results land in the goal's
    #: ``results[k]["before"]``, and a saved file is named in the command's answer
    before: list[ObserverAction] = field(default_factory=list)
    #: a sentence the command's answer carries (e.g. "on a new sheet"), said once the goal is done
    note: str = ""
    #: the plan's trajectories in its motion model's latent space, when the skill's model has one: each
    #: ``{"name": str, "t": (K,) s on the plan's clock, "z": (K, d)}``; said on ``plan/latent`` (a viewer's)
    latent: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class Rehearsal:
    """The outcome of running a plan in a private copy of the simulation.

    ``observations`` holds what the skill's observers (:attr:`Skill.observers`) saw in the rehearsal, by
    observer name (each observer's :meth:`Observer.read`).
    """

    t: np.ndarray
    q: np.ndarray
    tip: np.ndarray
    contact: np.ndarray
    problems: list[str]
    observations: dict[str, dict[str, Any]] = field(default_factory=dict)


@dataclass
class Verdict:
    ok: bool
    reason: str = ""
    data: dict[str, Any] = field(default_factory=dict)


@dataclass
class Execution:
    """What the routine loop reported when a plan's execution ended, and what the observers saw during it.

    ``report`` is the routine loop's ``execution_done`` (``ok``, ``reason``, ``tracking_rms_mm``,
    ``t_sim_from``, ``t_sim_to``, ...); ``observations`` each observer's :meth:`Observer.read` over the
    execution's window of simulation time.
    """

    ok: bool
    reason: str
    report: dict[str, Any]
    observations: dict[str, dict[str, Any]] = field(default_factory=dict)


@dataclass
class ObserverAction:
    """An operation of an observer the executive runs after an execution (e.g. save a picture of what it saw).

    A ``path`` argument is a name inside the group's data directory; the actuator refuses anything else.
    """

    observer: str
    op: str
    args: dict[str, Any] = field(default_factory=dict)


@dataclass
class Outcome:
    """A skill's judgement of an execution: what the executive stores and answers.

    ``ok`` False makes the command's answer a failure (``reason`` says why) and the stored episode
    ``failed``; ``data`` goes into the episode's meta, ``arrays`` into its arrays; ``actions`` are run
    after (their results land in ``data["actions"]``).
    """

    ok: bool
    reason: str = ""
    data: dict[str, Any] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    actions: list[ObserverAction] = field(default_factory=list)


#: the optional method of a skill that is given a view of long-term memory before it learns (:class:`MemoryView`)
MEMORY_HOOK = "use_memory"


@dataclass(frozen=True)
class MemoryModel:
    """One labelled behaviour model a :class:`MemoryView` lists: what it is, without its arrays.

    ``created`` tells apart models of the same id in two memory files (ids restart in every file): a cache
    keyed by ``(id, created)`` never mixes them; ``label`` is the label as it stands now (after any relabel)."""

    id: str
    label: str
    person: str | None
    created: float


@runtime_checkable
class MemoryView(Protocol):
    """What a skill's :data:`MEMORY_HOOK` (``use_memory(view)``) is given: the experience of the person teaching.

    ``person`` is who teaches the episode about to be learned (``meta.person``; ``isac teach --by``);
    ``skill`` the skill's name. :meth:`models` lists this person's labelled behaviour models of the skill as they
    stand now (a relabel or a confirmation shows at the next learning); :meth:`arrays` gives a listed model's
    arrays. A view is good for one learning; reading the arrays may cost a memory request, so a skill computes
    what it needs of a model once and keeps it by ``(id, created)``."""

    person: str
    skill: str

    def models(self) -> list[MemoryModel]:
        """The person's labelled behaviour models of the skill, oldest first."""
        ...

    def arrays(self, model_id: str) -> dict[str, np.ndarray] | None:
        """The arrays of a listed model (None: not at hand in this view; ask again at a later learning)."""
        ...


class LtmMemoryView:
    """A :class:`MemoryView` read straight from an open long-term memory file (``store``: an
    :class:`~isac_arch.memory.ltm.LtmStore`): what a benchmark or a test gives a skill; the central executive
    gives one it fetched through the memory agent."""

    def __init__(self, store: Any, person: str, skill: str):
        self.store, self.person, self.skill = store, person, skill

    def models(self) -> list[MemoryModel]:
        return [MemoryModel(e.id, e.label, self.person, float(e.created))
                for e in self.store.list(memory="procedural", kind="behaviour_model", skill=self.skill,
                                         status="labelled", person=self.person, meta=False)
                if e.label is not None]

    def arrays(self, model_id: str) -> dict[str, np.ndarray] | None:
        try:
            return dict(self.store.get(model_id, skip_prefix="png_").arrays)
        except KeyError:
            return None


class Skill:
    """Base class of a skill. Override the class attributes and the methods below.

    Optional hook: a skill that reads with its experience defines ``use_memory(view)`` (:data:`MEMORY_HOOK`):
    before each learning the executive calls it with a :class:`MemoryView` of the teaching person's labelled
    models of the skill, or with None (no person named, or the memory unavailable), and the skill's next
    :meth:`learn` may read it.
    """

    #: unique name, e.g. "writing"
    name: ClassVar[str] = ""
    version: ClassVar[str] = "0"
    description: ClassVar[str] = ""
    #: the lexicon entries it handles: category -> canonical entry -> words that mean it, e.g.
    #: ``{"action": {"write": ["write", "draw"]}, "object": {"6": ["six", "6"]}}``; the categories
    #: ``"modifier"``, ``"free"`` and ``"phrase"`` are described at :func:`merged_lexicon`
    lexicon: ClassVar[dict[str, dict[str, list[str]]]] = {}
    #: the episode kinds it learns from
    episode_kinds: ClassVar[tuple[str, ...]] = ("demonstration",)
    #: the schema of the ``meta`` it stores with a behaviour model in procedural memory
    model_schema: ClassVar[type[BaseModel] | None] = None
    #: names of the observers (``isac_arch.observers`` entry points) whose readings its assess and outcome get
    observers: ClassVar[tuple[str, ...]] = ()
    #: the arrays of its behaviour models its memory hook reads (:class:`MemoryView.arrays`; empty: all of them
    #: but the pictures): the executive fetches and holds only these
    memory_arrays: ClassVar[tuple[str, ...]] = ()

    def __init__(self, config: dict[str, Any] | None = None, *, body: BodySpec | None = None):
        self.config = dict(config or {})
        #: the body the group drives (its joints, tool frame, surfaces: :class:`~isac_arch.body.BodySpec`), given
        #: by the executive; None where a skill is loaded for its lexicon only (the goal and speech agents)
        self.body = body

    # learning stage -----------------------------------------------------------------------------------
    def learn(self, episode: Episode) -> Learned:
        raise NotImplementedError(f"skill {self.name!r} does not learn")

    # generation stage ---------------------------------------------------------------------------------
    def expand(self, goal: Goal) -> list[str]:
        """The labels of the behaviour models a goal needs, in order (default: the object itself)."""
        return [goal.object]

    def stand_ins(self, label: str) -> list[str]:
        """Labels whose models may serve for ``label`` when no model is labelled so, best first (default none).

        E.g. a skill whose labels have a case may offer a label's other case where the two are one shape."""
        return []

    def plan(self, goal: Goal, models: list[StoredModel], context: dict[str, Any]) -> Plan:
        raise NotImplementedError(f"skill {self.name!r} does not plan")

    def assess(self, goal: Goal, plan: Plan, rehearsal: Rehearsal) -> Verdict:
        """Judge a rehearsal, before the arm moves: default, ok unless the rehearsal met a problem."""
        return Verdict(ok=not rehearsal.problems, reason="; ".join(rehearsal.problems))

    def outcome(self, goal: Goal, plan: Plan, execution: Execution) -> Outcome:
        """Judge an execution, after the arm moved: default, what the routine loop reported."""
        return Outcome(ok=execution.ok, reason=execution.reason)

    @classmethod
    def describe(cls) -> dict[str, Any]:
        return {
            "name": cls.name,
            "version": cls.version,
            "description": cls.description,
            "lexicon": cls.lexicon,
            "episode_kinds": list(cls.episode_kinds),
            "model_schema": cls.model_schema.model_json_schema() if cls.model_schema else None,
            "observers": list(cls.observers),
        }


@dataclass
class TeachingPath:
    """Where a teacher drags the tool tip during a demonstration, in the world frame.

    ``t`` (M,) s from 0, increasing; ``tip`` (M, 3) the tool tip, m, world frame; ``press`` (M,) in [0, 1],
    how hard the teacher presses the tool onto the work surface (1: the skill's pressing force; 0: free in
    the air). ``meta`` is what the teacher knows of the demonstration (what was meant, where it came from):
    stored with the episode under ``teacher_*`` keys for evaluation, never given to a skill's ``learn``.
    """

    t: np.ndarray
    tip: np.ndarray
    press: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, float)
        self.tip = np.asarray(self.tip, float)
        self.press = np.asarray(self.press, float)
        M = len(self.t)
        if M < 2 or self.tip.shape != (M, 3) or self.press.shape != (M,):
            raise ValueError(f"a teaching path needs t (M,), tip (M, 3) and press (M,) with M >= 2; got "
                             f"{self.t.shape}, {self.tip.shape}, {self.press.shape}")
        if not (np.all(np.isfinite(self.tip)) and np.all(np.diff(self.t) > 0)):
            raise ValueError("a teaching path needs finite tip positions and strictly increasing t")


class Teacher:
    """Makes the paths a person would drag the arm along to demonstrate a skill (``isac teach``).

    Override :attr:`name`, :attr:`skill`, :attr:`items` (what can be taught, for ``isac teach --list``) and
    :meth:`path`. ``args`` come from the CLI's ``--set key=value`` (and ``--at``, ``--size-mm``); raise
    :class:`ValueError` with a message that says what to give instead.

    :meth:`path` receives the body's :class:`~isac_arch.body.BodyPhysics` at its home pose (a private copy):
    ``physics.spec`` is the declaration (joints, tool frame, surfaces with their extent and reach),
    ``physics.surface_placement()`` the default surface's frame ``oMsurface`` in the world, and
    ``physics.tool_position()`` where the tool is at home, relative to which the path is laid.
    """

    name: ClassVar[str] = ""
    #: the skill whose demonstrations it gives
    skill: ClassVar[str] = ""
    #: the episode kind the recorded demonstration is stored as
    episode_kind: ClassVar[str] = "demonstration"
    #: what it can teach: item -> one line of help (e.g. {"6": "a handwritten six"})
    items: ClassVar[dict[str, str]] = {}
    description: ClassVar[str] = ""
    #: an item it teaches and a command that then uses what was learned (``("1", "write one")``): what a
    #: benchmark that needs some task teaches and commands (``isac bench chaos``); None: it gives none
    example: ClassVar[tuple[str, str] | None] = None

    def __init__(self, config: dict[str, Any] | None = None):
        self.config = dict(config or {})

    #: the figures :meth:`measure` gives (each a share, 0-1), and the least median of each a benchmark asks
    #: for (``{"coverage": 0.99}``); empty: it measures nothing
    measures: ClassVar[dict[str, float]] = {}

    def path(self, physics: BodyPhysics, item: str, args: dict[str, Any]) -> TeachingPath:
        raise NotImplementedError(f"teacher {self.name!r} has no path")

    def measure(self, item: str, args: dict[str, Any], observations: dict[str, dict[str, Any]]) -> dict[str, float]:
        """How closely a command that used what was learned from ``item`` (taught with ``args``) reproduced
        this teacher's path: ``observations`` are the observers' reads over the command's execution (as
        :class:`Execution` has them); figure -> value, as :attr:`measures` names them. A benchmark that
        teaches and commands calls it (``isac bench hosts``); by default it measures nothing."""
        return {}

    @classmethod
    def describe(cls) -> dict[str, Any]:
        return {"name": cls.name, "skill": cls.skill, "episode_kind": cls.episode_kind, "items": cls.items,
                "description": cls.description, "example": list(cls.example) if cls.example else None}


class ObserverContext:
    """What an observer's operations may touch outside the physics: files inside the group's data directory."""

    def __init__(self, data_dir: Any):
        from pathlib import Path

        self.data_dir = Path(data_dir).resolve()

    def path(self, name: str) -> Any:
        """``name`` (relative) inside the data directory; anything that would leave it is refused."""
        from pathlib import Path

        p = Path(str(name))
        full = (self.data_dir / p).resolve()
        if p.is_absolute() or (full != self.data_dir and self.data_dir not in full.parents):
            raise ValueError(f"path {name!r} is outside the group's data directory {self.data_dir}: give a "
                             "name relative to it")
        from .credential import is_protected

        if is_protected(full):  # a request could otherwise overwrite the group's secrets with a picture
            raise ValueError(f"path {name!r} is the group's credential: choose another name")
        full.parent.mkdir(parents=True, exist_ok=True)
        return full


class Observer:
    """Watches the physics at every control step and is read through the actuator and in rehearsal.

    Override :attr:`name`, :meth:`update` and :meth:`read`; further operations are methods
    ``op_<name>(args, ctx) -> dict`` (``actuator.query observe {"observer", "op", "args"}``), where ``ctx``
    gives :meth:`ObserverContext.path` to confine any file to the group's data directory.
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""

    def __init__(self, config: dict[str, Any] | None = None):
        self.config = dict(config or {})

    def update(self, physics: BodyPhysics) -> None:
        """Called after every control step (during a demonstration too), with the body's
        :class:`~isac_arch.body.BodyPhysics`."""

    def on_demonstration(self, active: bool) -> None:
        """Called when a demonstration begins (``True``) and ends (``False``): what the teacher does may belong
        elsewhere than the work (the writing skill's teaching sheet)."""

    def status(self, physics: BodyPhysics) -> dict[str, Any]:
        """A short summary for the actuator's ``state`` (what a skill's ``plan`` gets as ``context``)."""
        return {}

    def read(self, t_from: float | None = None, t_to: float | None = None) -> dict[str, Any]:
        """What it saw between two moments of simulation time (None: unbounded), JSON-able."""
        return {}

    def clear(self) -> dict[str, Any]:
        return {}

    @classmethod
    def ops(cls) -> list[str]:
        return sorted(n[3:] for n in dir(cls) if n.startswith("op_"))


def _discover(group: str, base: type, what: str) -> dict[str, Any]:
    found: dict[str, Any] = {}
    for ep in entry_points(group=group):
        try:
            cls = ep.load()
        except Exception as exc:
            log.error("%s entry point %s = %s cannot be loaded: %s", what, ep.name, ep.value, exc)
            continue
        if not (isinstance(cls, type) and issubclass(cls, base)):
            log.error("%s entry point %s = %s is not an isac_arch.skills.%s subclass", what, ep.name, ep.value,
                      base.__name__)
            continue
        if not cls.name:
            log.error("%s %s has no name", what, ep.value)
            continue
        if cls.name in found:
            log.error("two %ss are named %r (%s, %s): keeping the first", what, cls.name,
                      found[cls.name].__module__, cls.__module__)
            continue
        found[cls.name] = cls
    return found


def discover_skills() -> dict[str, type[Skill]]:
    """Every installed skill, by name; a broken one is logged and skipped, not fatal."""
    return _discover(ENTRY_POINT_GROUP, Skill, "skill")


def discover_teachers() -> dict[str, type[Teacher]]:
    """Every installed teacher, by name (entry points ``isac_arch.teachers``)."""
    return _discover(TEACHERS_GROUP, Teacher, "teacher")


def discover_observers() -> dict[str, type[Observer]]:
    """Every installed observer, by name (entry points ``isac_arch.observers``)."""
    return _discover(OBSERVERS_GROUP, Observer, "observer")


def merged_lexicon(core: dict[str, dict[str, list[str]]],
                   skills: dict[str, type[Skill]]) -> dict[str, list[dict[str, Any]]]:
    """word -> its meanings ``{"category", "entry", "skill"}``, from the config's lexicon and every skill's.

    A word may mean different things to different skills ("six" to writing, "six" to counting); the
    action's skill picks the meaning of its objects. Three more categories a skill may declare:
    ``"modifier"``, entries ``"key=value"`` whose words set ``goal.modifiers[key] = value`` on the object that
    follows ("capital": ``case=upper``); ``"free"``, entries naming a slot whose "words" are regular
    expressions: a word after the skill's action that it has no entry for and that matches one becomes the
    object, as typed ("write ISAC"); ``"phrase"``, entries naming an object of several words whose "words"
    are references ``"module:function"`` to a function that reads it (:func:`isac_arch.language.parse_command`
    says what it is given and returns: "one hundred and five" -> one object "105"). Patterns and phrase
    readers are kept under the key ``""`` (no word is empty), a reader as its reference (the lexicon stays
    JSON); a reference that does not resolve to a function is logged and left out, as a broken skill is.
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
                    if cat == "free":  # a pattern, not a word: kept as written, under a key no word can be
                        words.setdefault("", []).append({"category": cat, "entry": canon, "pattern": w,
                                                         "skill": sname})
                    elif cat == "phrase":  # a reader of several words, by reference, under the same key
                        if _resolves(w, sname):
                            words.setdefault("", []).append({"category": cat, "entry": canon, "reader": w,
                                                             "skill": sname})
                    else:
                        add(w, {"category": cat, "entry": canon, "skill": sname})
    return words


@functools.lru_cache(maxsize=None)
def phrase_reader(ref: str) -> Callable[[list[str]], tuple[str, int] | None]:
    """The function a lexicon's phrase reader reference ``"module:function"`` names (imported once).

    Raises ImportError, AttributeError or ValueError when it names none."""
    module, sep, attr = ref.partition(":")
    if not (module and sep and attr):
        raise ValueError(f"a phrase reader is 'module:function', not {ref!r}")
    obj: Any = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    if not callable(obj):
        raise ValueError(f"{ref!r} is not a function")
    return obj


def _resolves(ref: str, skill: str) -> bool:
    """Whether a phrase reader's reference names a function (logged when it does not)."""
    try:
        phrase_reader(ref)
    except (ImportError, AttributeError, ValueError) as exc:
        log.error("skill %s: its phrase reader %r cannot be loaded (%s): left out of the lexicon", skill, ref, exc)
        return False
    return True
