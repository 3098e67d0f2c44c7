"""Teaching sessions as a person gives them, corrections included (issue 28): the engine of ``isac bench sessions``.

Each skill that reads characters measures its recogniser with it (the digits skill's ``isac bench sessions``,
the letters skill's ``isac bench letters-sessions``, which ``isac bench sessions --data FILE`` runs on a file of
letters). For every writer of the characters whom no part of the recogniser was fitted on (the caller's
``fitted`` writers are left out), one session: the writer's characters in a random order (seeded per writer,
so a writer's session is the same whatever ``limit_writers``), each

1. taught through the arm (:func:`isac_handwriting.teaching.teach`, in this process, as the labelling benches
   do; the demonstrations the arm gives are cached by sample id, strokes, body and teaching parameters under a
   cache dir, ``~/.cache/isac/demonstrations`` by default, so a second run does not teach again);
2. stored and learned as the group does it: the episode in the session's own SQLite long-term memory (a real
   :class:`~isac_arch.memory.ltm.LtmStore` file, one per session) with the person's name in its meta, then the
   skill's ``learn``, its behaviour model, its semantic label and the episode's label, as the encoder and the
   central executive store them;
3. labelled by the robot; a wrong label is corrected as a person would, through the path of ``isac memory
   relabel`` on the file (:meth:`LtmStore.relabel` of the model; then, as the executive does on
   ``label_changed``, its episode and a semantic entry of ``source: person``). A missing label (a question the
   robot asks, its confidence below its threshold) is answered the same way and counted as a correction the
   person had to make, not as an error.

Figures (per writer too): the accuracy of the session (right among the labels the robot gave; questions are
not errors, ``right_of_all`` counts them as not right; ``accuracy_either_case`` counts a letter read in the
other case as right), of the first demonstration of each class (the writer-independent case), after the
writer's first correction, and on the classes already corrected once; corrections (wrong labels and
questions) per 50 demonstrations after the first ten; labelling p50 (the skill's own
``timings_ms.labelling_ms``). The caller's ``goals`` are judged from them.

The memory hook. Before each demonstration is learned, a skill that has a method named :data:`MEMORY_HOOK`
(``use_memory``) is given ``use_memory(SessionMemory(store, person, skill))``, the session's memory as it stands
(every earlier demonstration of this person, labelled or corrected); the same demonstration is then learned
again after ``use_memory(None)``, which is the writer-independent reading the first demonstrations are compared
with. A skill without the method is measured as it is: its one reading is both, and the result says so
(``recogniser.reads_memory``).

Reading with a large memory (``memory_models=N``; ``--memory-models N`` of ``isac bench sessions`` and ``isac
bench letters-sessions``; default 0: off). After the sessions, the knowledge models of the sessions' first N
demonstrations (all writers pooled, in session order; real models learned from real demonstrations, labelled as
the session left them, corrections included; their arrays but the pictures, ``png_*``) are stored as one
person's (:data:`MEMORY_PERSON`) in a fresh SQLite LTM file (a real :class:`~isac_arch.memory.ltm.LtmStore`,
``memory-N-models.sqlite`` beside the sessions' files), and the next ``memory_readings``
(:data:`MEMORY_READINGS`, 60) demonstrations of the sessions are labelled with it through the skill's
:data:`MEMORY_HOOK`, as a session does (:func:`_learn`; the learned models are not stored, so the memory stays
at N). Twice: first the core's :class:`~isac_arch.skills.LtmMemoryView` given as it is (it lists the models
itself, inside the timed labelling; the first reading, which places all N models, is reported apart and left
out of its p50), then the executive's view: the models listed before each learning and the arrays the skill's
``memory_arrays`` names (as :meth:`isac_arch.agents.executive.CentralExecutiveAgent._memory_view` gives them).
``labelling_ms_p50_with_memory`` (the skill's ``timings_ms.labelling_ms``, the executive's view) is judged
against :data:`MEMORY_GOAL` when N is at least :data:`MEMORY_GOAL_MODELS`; ``memory`` holds the rest (the
self-listing p50, the first reading, how many of the readings were right). Too few demonstrations for N + the
readings is a ``ValueError`` (take more writers).

The module imports numpy only at its top (``isac --help`` lists the verbs that run it and must not import the
learning stack).
"""

from __future__ import annotations

import hashlib
import json
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["MEMORY_GOAL", "MEMORY_GOAL_MODELS", "MEMORY_HOOK", "MEMORY_PERSON", "MEMORY_READINGS", "PER", "WARM_UP",
           "SessionMemory", "by_position", "default_cache_dir", "judge", "plots", "rows", "run_sessions",
           "writer_table"]

#: the method a skill offers to be given the session's long-term memory before it learns a demonstration
MEMORY_HOOK = "use_memory"
#: corrections are counted per this many demonstrations, after the first :data:`WARM_UP` of each session
PER = 50
WARM_UP = 10
#: reading with a large memory (``memory_models``): the demonstrations labelled with it, the person the models
#: are stored as, and the goal of its labelling p50 (ms; issue 28), judged when it holds MEMORY_GOAL_MODELS or more
MEMORY_READINGS = 60
MEMORY_PERSON = "one-person"
MEMORY_GOAL: tuple[str, float] = ("<=", 50.0)
MEMORY_GOAL_MODELS = 1000
#: what a cached demonstration holds; a change of the teaching (its parameters) is a new key
_CACHE_VERSION = 1


@dataclass(frozen=True)
class SessionMemory:
    """What a skill's :data:`MEMORY_HOOK` is given: the session's long-term memory and who is teaching.

    ``store`` is an open :class:`~isac_arch.memory.ltm.LtmStore` (read it; the bench writes); ``person`` the
    writer's name as ``isac teach --by`` stores it (``meta.person`` of their entries: ``store.list(person=...)``);
    ``skill`` the skill's name (its entries' ``skill``). It is an :class:`isac_arch.skills.MemoryView` too
    (:meth:`models`, :meth:`arrays`), the view the central executive gives a skill."""

    store: Any
    person: str
    skill: str

    def models(self) -> list[Any]:
        """The person's labelled models of the skill (:meth:`isac_arch.skills.MemoryView.models`)."""
        from isac_arch.skills import LtmMemoryView

        return LtmMemoryView(self.store, self.person, self.skill).models()

    def arrays(self, model_id: str) -> dict[str, np.ndarray] | None:
        """A listed model's arrays (:meth:`isac_arch.skills.MemoryView.arrays`)."""
        from isac_arch.skills import LtmMemoryView

        return LtmMemoryView(self.store, self.person, self.skill).arrays(model_id)


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/isac/demonstrations`` (``~/.cache/isac/demonstrations``): never in the repository."""
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "isac" / "demonstrations"


def _teaching_params(body: str, at: tuple[float, float], sample_hz: float, params: Any,
                     extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Everything that makes a demonstration what it is, besides the character: part of the cache key (``extra``:
    what the caller's ``prepare`` does to a character, e.g. the letter teacher's pace)."""
    p = asdict(params) if is_dataclass(params) else dict(vars(params))
    out = {"v": _CACHE_VERSION, "body": body, "at": [float(a) for a in at], "sample_hz": float(sample_hz),
           "size_mm": 40.0, "teach": {k: v for k, v in p.items() if isinstance(v, (int, float, str, bool))}}
    return {**out, **({"prepare": extra} if extra else {})}


def _cache_key(d: Any, teaching: dict[str, Any]) -> str:
    h = hashlib.sha1(json.dumps(teaching, sort_keys=True).encode())
    h.update(d.id.encode())
    for s in d.strokes:
        h.update(np.ascontiguousarray(s, dtype=float).tobytes())
    return h.hexdigest()


def _demonstration(ph: Any, d: Any, at: tuple[float, float], teaching: dict[str, Any],
                   cache_dir: Path | None, prepare: Callable[[Any], Any] | None = None) -> dict[str, np.ndarray]:
    """The arrays the arm's demonstration of ``d`` records (``theta``, ``contact``, ``force``): from the cache when
    it holds this sample taught so, else taught through the arm (and cached); ``prepare`` makes of ``d`` the
    character the teacher guides the arm along (its effect is in ``teaching``)."""
    from isac_handwriting.strokes import teacher_path
    from isac_handwriting.teaching import teach

    path = cache_dir / f"{_cache_key(d, teaching)}.npz" if cache_dir is not None else None
    if path is not None and path.is_file():
        try:
            with np.load(path) as z:
                return {k: z[k] for k in ("theta", "contact", "force")}
        except (OSError, ValueError, KeyError):
            pass  # a damaged entry is taught again
    ph.reset()
    ep = teach(ph, teacher_path(prepare(d) if prepare is not None else d, at=at), sample_hz=teaching["sample_hz"])
    arrays = {"theta": ep.theta(), "contact": np.asarray(ep.contact, bool), "force": np.asarray(ep.force, float)}
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    return arrays


def _store_episode(store: Any, d: Any, person: str, skill: str, arrays: dict[str, np.ndarray],
                   sample_hz: float, teacher: str, kind: str) -> str:
    """The demonstration as the encoder stores it: episodic, unlabelled, what the teacher meant as teacher_*."""
    meta = {"sample_hz": sample_hz, "n_samples": int(len(arrays["theta"])), "teach_id": f"session-{d.id}",
            "teacher": teacher, "item": d.label, "teacher_label": d.label, "teacher_sample": d.id,
            "teacher_writer": d.writer, "teacher_size_mm": 40.0, "person": person}
    return store.put("episodic", kind, meta=meta, arrays=arrays, status="unlabelled", skill=skill)


def _store_learned(store: Any, learned: Any, episode: str, person: str, skill: str, learning_s: float) -> str:
    """The behaviour model as the central executive stores it (its label's semantic entry, the episode's label)."""
    from isac_arch.messages import json_safe

    meta = json_safe({**learned.meta, "confidence": learned.confidence, "evidence": learned.evidence,
                      "learning_s": learning_s, "episode": episode, "person": person})
    label = learned.label
    model = store.put("procedural", "behaviour_model", meta=meta, arrays=dict(learned.arrays), label=label,
                      status="labelled" if label is not None else "unlabelled", skill=skill, parent=episode)
    if label is not None:
        store.put("semantic", "label", meta={"model": model, "confidence": learned.confidence, "skill": skill,
                                             "person": person}, label=label, skill=skill, parent=model)
        store.relabel(episode, label)
    return model


def _correct(store: Any, model: str, label: str, skill: str) -> None:
    """A person's correction: ``isac memory relabel MODEL LABEL`` on the file (:meth:`LtmStore.relabel`), then what
    the executive does on ``label_changed``: the episode relabelled, a semantic entry of ``source: person``."""
    old = store.get(model, arrays=False)
    entry = store.relabel(model, label)
    if entry.parent:
        store.relabel(entry.parent, label)
    store.put("semantic", "label", meta={"model": model, "confidence": 1.0, "skill": skill, "source": "person",
                                         "old_label": old.label}, label=label, skill=skill, parent=model)


def _learn(skill: Any, episode: Any, memory: SessionMemory | None) -> tuple[Any, float]:
    hook = getattr(skill, MEMORY_HOOK, None)
    if callable(hook):
        hook(memory)
    t0 = time.perf_counter()
    learned = skill.learn(episode)
    return learned, time.perf_counter() - t0


def _session(skill: Any, ph: Any, chars: list[Any], store: Any, person: str, at: tuple[float, float],
             teaching: dict[str, Any], cache_dir: Path | None, advance: Any, *, teacher: str, kind: str,
             prepare: Callable[[Any], Any] | None) -> list[dict[str, Any]]:
    """One writer's session, in order: a row per demonstration (what was taught, read, corrected)."""
    from isac_arch.skills import Episode
    from isac_handwriting.teaching import UnreachablePathError

    reads_memory = callable(getattr(skill, MEMORY_HOOK, None))
    out: list[dict[str, Any]] = []
    seen: set[str] = set()
    corrected: set[str] = set()
    corrections = 0
    for i, d in enumerate(chars):
        row: dict[str, Any] = {"writer": person, "id": d.id, "label": d.label, "index": i,
                               "first_of_class": d.label not in seen, "class_corrected_before": d.label in corrected,
                               "after_first_correction": corrections > 0}
        seen.add(d.label)
        try:
            arrays = _demonstration(ph, d, at, teaching, cache_dir, prepare)
        except UnreachablePathError as exc:
            out.append({**row, "error": str(exc)})
            advance()
            continue
        episode = _store_episode(store, d, person, skill.name, arrays, teaching["sample_hz"], teacher, kind)
        ep = Episode(id=episode, kind=kind, meta={"person": person}, arrays=arrays)
        try:
            learned, dt = _learn(skill, ep, SessionMemory(store, person, skill.name))
            alone = _learn(skill, ep, None)[0] if reads_memory else learned
        except Exception as exc:  # a demonstration that cannot be learned is a result too (the episode stays)
            out.append({**row, "episode": episode, "error": f"{type(exc).__name__}: {exc}"})
            advance()
            continue
        model = _store_learned(store, learned, episode, person, skill.name, dt)
        read = learned.label
        row.update(episode=episode, model=model, read=read, best=learned.evidence.get("best"),
                   confidence=float(learned.confidence), question=read is None, right=read == d.label,
                   wrong=read is not None and read != d.label, writer_independent=alone.label,
                   right_either_case=read is not None and read.lower() == d.label.lower(),
                   labelling_ms=float(learned.meta.get("timings_ms", {}).get("labelling_ms", float("nan"))))
        row["correction"] = row["question"] or row["wrong"]
        if row["correction"]:
            _correct(store, model, d.label, skill.name)
            corrections += 1
            corrected.add(d.label)
        out.append(row)
        advance()
    return out


def _gather(store: Any, got: list[dict[str, Any]], pool: dict[str, list[Any]], n_models: int,
            n_readings: int) -> None:
    """Into ``pool``, from a session's open ``store``: the models of its demonstrations (``got``'s rows) while
    fewer than ``n_models`` are pooled (as they stand: label, meta, arrays but the pictures), then the
    demonstrations to read with them (arrays and what was taught) while fewer than ``n_readings``."""
    for r in got:
        if "error" in r:
            continue
        if len(pool["models"]) < n_models:
            pool["models"].append(store.get(r["model"], skip_prefix="png_"))
        elif len(pool["readings"]) < n_readings:
            pool["readings"].append((r["label"], dict(store.get(r["episode"]).arrays)))
        else:
            return


class _ListedView:
    """The executive's view for one learning: the models listed before it, the arrays the skill names."""

    def __init__(self, view: Any, wanted: tuple[str, ...]):
        self.person, self.skill = view.person, view.skill
        self._view, self._wanted = view, wanted
        self._models = view.models()

    def models(self) -> list[Any]:
        return list(self._models)

    def arrays(self, model_id: str) -> dict[str, np.ndarray] | None:
        a = self._view.arrays(model_id)
        return a if a is None or not self._wanted else {k: v for k, v in a.items() if k in self._wanted}


def _labelling_ms(learned: Any) -> float:
    return float(learned.meta.get("timings_ms", {}).get("labelling_ms", float("nan")))


def _read_with_memory(skill: Any, pool: dict[str, list[Any]], path: Path, kind: str) -> dict[str, Any]:
    """``pool``'s models stored as :data:`MEMORY_PERSON`'s in a fresh LTM file at ``path``, its readings learned
    with that memory (the view listing the models itself, then the executive's view): the figures."""
    from isac_arch.memory.ltm import LtmStore
    from isac_arch.skills import Episode, LtmMemoryView

    path.unlink(missing_ok=True)
    wanted = tuple(getattr(skill, "memory_arrays", ()) or ())
    ms: dict[str, list[float]] = {"view_lists_itself": [], "listed_before": []}
    right = 0
    with LtmStore(path) as store:
        for m in pool["models"]:
            store.put("procedural", "behaviour_model", meta={**m.meta, "person": MEMORY_PERSON},
                      arrays=dict(m.arrays), label=m.label, status="labelled", skill=skill.name)
        in_file = store.count(memory="procedural", kind="behaviour_model", skill=skill.name, status="labelled",
                              person=MEMORY_PERSON)
        view = LtmMemoryView(store, MEMORY_PERSON, skill.name)
        for mode in ms:
            for i, (label, arrays) in enumerate(pool["readings"]):
                ep = Episode(id=f"reading-{i}", kind=kind, meta={"person": MEMORY_PERSON}, arrays=arrays)
                learned = _learn(skill, ep, view if mode == "view_lists_itself" else _ListedView(view, wanted))[0]
                ms[mode].append(_labelling_ms(learned))
                right += mode == "listed_before" and learned.label == label
        _learn(skill, Episode(id="reading-alone", kind=kind, meta={}, arrays=pool["readings"][0][1]), None)
    first, rest = ms["view_lists_itself"][0], ms["view_lists_itself"][1:]
    return {"models": len(pool["models"]), "models_in_file": in_file, "person": MEMORY_PERSON,
            "readings": len(pool["readings"]), "right": int(right),
            "labelling_ms_p50_listed_before": statistics.median(ms["listed_before"]),
            "labelling_ms_p50_view_lists_itself": statistics.median(rest) if rest else None,
            "first_reading_ms": first, "labelling_ms": ms}


def _share(rows: list[dict[str, Any]], key: str = "right", among: str | None = "labelled") -> float | None:
    """The share of ``rows`` with ``key``; among the labelled ones (questions are no errors) unless ``among``."""
    pool = [r for r in rows if not r["question"]] if among == "labelled" else rows
    return sum(bool(r[key]) for r in pool) / len(pool) if pool else None


def _wi_share(rows: list[dict[str, Any]]) -> float | None:
    """The writer-independent reading's accuracy (right among the labels it gave) on ``rows``."""
    pool = [r for r in rows if r["writer_independent"] is not None]
    return sum(r["writer_independent"] == r["label"] for r in pool) / len(pool) if pool else None


def _figures(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The session figures of ``rows`` (one writer's or all of them, pooled)."""
    after_ten = [r for r in rows if r["index"] >= WARM_UP]
    first = [r for r in rows if r["first_of_class"]]
    per50 = PER * sum(r["correction"] for r in after_ten) / len(after_ten) if after_ten else None
    return {
        "n": len(rows), "right": sum(r["right"] for r in rows), "wrong": sum(r["wrong"] for r in rows),
        "questions": sum(r["question"] for r in rows), "corrections": sum(r["correction"] for r in rows),
        "accuracy": _share(rows), "right_of_all": _share(rows, among=None),
        "accuracy_either_case": _share(rows, "right_either_case"),
        "n_first": len(first), "accuracy_first": _share(first),
        "writer_independent_first": _wi_share(first), "writer_independent": _wi_share(rows),
        "n_after_first_correction": sum(r["after_first_correction"] for r in rows),
        "accuracy_after_first_correction": _share([r for r in rows if r["after_first_correction"]]),
        "n_class_corrected_before": sum(r["class_corrected_before"] for r in rows),
        "accuracy_class_corrected_before": _share([r for r in rows if r["class_corrected_before"]]),
        "n_after_ten": len(after_ten), "corrections_after_ten": sum(r["correction"] for r in after_ten),
        "corrections_per_50_after_ten": per50,
    }


def _sessions_of(chars: list[Any], limit_writers: int | None, per_writer: int | None, seed: int,
                 min_per_writer: int = 1, arrange: Callable[[list[Any]], list[Any]] | None = None
                 ) -> dict[str, list[Any]]:
    """Each chosen writer's characters in the order of their session: the writers with at least
    ``min_per_writer`` characters drawn in a seeded order (the first ``limit_writers``), each writer's characters
    shuffled with a seed of their own (``per_writer``: the first N), then ``arrange``d (e.g. one case after the
    other, as a teacher teaches them)."""
    by: dict[str, list[Any]] = {}
    for d in chars:
        by.setdefault(d.writer, []).append(d)
    names = sorted(w for w, own in by.items() if len(own) >= min_per_writer)
    order = [names[i] for i in np.random.default_rng(seed).permutation(len(names))]
    out = {}
    for w in order[:limit_writers] if limit_writers is not None else order:
        own = sorted(by[w], key=lambda d: d.id)
        rng = np.random.default_rng([seed, int(hashlib.sha1(w.encode()).hexdigest()[:8], 16)])
        session = [own[i] for i in rng.permutation(len(own))][:per_writer]
        out[w] = arrange(session) if arrange is not None else session
    return out


def judge(out: dict[str, Any], goals: dict[str, tuple[str, float]]) -> dict[str, dict[str, Any]]:
    """Each goal (figure of ``out`` -> (``">="`` or ``"<="``, bound)) judged from ``out``'s figure."""
    return {k: {"goal": f"{op} {v}", "value": out.get(k),
                "met": out.get(k) is not None and bool(out[k] <= v if op == "<=" else out[k] >= v)}
            for k, (op, v) in goals.items()}


def run_sessions(characters: list[Any], skill: Any, *, fitted: set[str], threshold: float,
                 goals: dict[str, tuple[str, float]], data_name: str, body: Any = None, teacher: str,
                 episode_kind: str = "demonstration", prepare: Callable[[Any], Any] | None = None,
                 prepare_params: dict[str, Any] | None = None, limit_writers: int | None = None,
                 per_writer: int | None = None, min_per_writer: int = 1, seed: int = 0,
                 cache_dir: str | Path | None = "default", keep: str | Path | None = None,
                 extra_figures: Callable[[list[dict[str, Any]]], dict[str, Any]] | None = None,
                 arrange: Callable[[list[Any]], list[Any]] | None = None,
                 recogniser: dict[str, Any] | None = None, memory_models: int = 0,
                 memory_readings: int = MEMORY_READINGS, progress: bool = True) -> dict[str, Any]:
    """A session per writer of ``characters`` (:class:`~isac_handwriting.strokes.Character`) not in ``fitted``
    (the writers any part of the skill's recogniser was fitted on), of at least ``min_per_writer`` characters.

    ``skill`` learns each demonstration (one with a :data:`MEMORY_HOOK` is given each session's memory);
    ``threshold`` is its recogniser's (reported); ``teacher`` and ``episode_kind`` are what the episodes are
    stored as (the teacher's name, the skill's episode kind); ``prepare`` makes of a character the one the teacher
    guides the arm along (``prepare_params``: what it does, part of the cache key). ``cache_dir``: where the arm's
    demonstrations are cached (``"default"``: :func:`default_cache_dir`; None: teach every one); ``keep``: a
    folder to keep each session's LTM file in (default: a temporary one, removed); ``extra_figures(rows)``: more
    figures of the pooled rows; ``arrange(session)``: the order of a writer's shuffled session (e.g. capitals
    first); ``goals``: figure -> (op, bound), judged into ``judged``; ``memory_models``/``memory_readings``:
    reading with a memory of that many of the sessions' models after the sessions (see the module; 0: not).
    Returns the pooled figures (see the module), ``per_writer``, ``judged``, ``recogniser`` (what was measured)
    and a row per demonstration. JSON-able."""
    from isac_arch.body.physics import BodyPhysics
    from isac_arch.body.teaching import TeachParams
    from isac_arch.memory.ltm import LtmStore
    from isac_handwriting.bench import progress_bar
    from isac_handwriting.teaching import reach_centre_mm

    t_start = time.time()
    ph = BodyPhysics.of(body)
    usable = [d for d in characters if d.writer not in fitted]
    sessions = _sessions_of(usable, limit_writers, per_writer, seed, min_per_writer, arrange)
    if not sessions:
        raise ValueError(f"{data_name}: no writer of at least {min_per_writer} characters whom no part of the "
                         f"recogniser was fitted on ({len(usable)} such characters of {len(characters)})")
    assert not (set(sessions) & fitted)
    if memory_models < 0 or memory_readings < 1:
        raise ValueError(f"memory models must be at least 0 and readings at least 1; got {memory_models}, "
                         f"{memory_readings}")
    total = sum(map(len, sessions.values()))
    if memory_models and total < memory_models + memory_readings:
        raise ValueError(f"{data_name}: {memory_models} models in memory and {memory_readings} readings with them "
                         f"need {memory_models + memory_readings} demonstrations; the sessions of "
                         f"{len(sessions)} writers give {total} (take more writers)")
    at = reach_centre_mm(ph.spec)
    teaching = _teaching_params(ph.spec.name, at, 100.0, TeachParams(), prepare_params)
    cache = default_cache_dir() if cache_dir == "default" else Path(cache_dir) if cache_dir is not None else None
    rows_: list[dict[str, Any]] = []
    ltm_files: dict[str, str] = {}
    checks: dict[str, dict[str, int]] = {}
    with tempfile.TemporaryDirectory(prefix="isac-sessions-") as tmp:
        where = Path(keep) if keep is not None else Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        pool: dict[str, list[Any]] = {"models": [], "readings": []}
        with progress_bar(f"sessions of {len(sessions)} writers", total, progress) as advance:
            for n, (writer, own) in enumerate(sessions.items()):
                path = where / f"session-{n:03d}-{hashlib.sha1(writer.encode()).hexdigest()[:8]}.sqlite"
                path.unlink(missing_ok=True)
                with LtmStore(path) as store:
                    got = _session(skill, ph, own, store, writer, at, teaching, cache, advance, teacher=teacher,
                                   kind=episode_kind, prepare=prepare)
                    # what LTM holds of the session: the person's models, and those a person relabelled
                    models = store.list(memory="procedural", person=writer)
                    checks[writer] = {"models": len(models),
                                      "relabelled_by_person": sum(bool(m.meta.get("label_history")) for m in models),
                                      "person_labels": sum(e.meta.get("source") == "person"
                                                           for e in store.list(memory="semantic"))}
                    if memory_models:
                        _gather(store, got, pool, memory_models, memory_readings)
                rows_ += got
                if keep is not None:
                    ltm_files[writer] = str(path)
        memory = None
        if memory_models:
            if len(pool["readings"]) < memory_readings:  # demonstrations that could not be taught or learned
                raise ValueError(f"{data_name}: {memory_models} models and {memory_readings} readings need more "
                                 f"demonstrations than the sessions learned (take more writers)")
            mpath = where / f"memory-{memory_models}-models.sqlite"
            memory = _read_with_memory(skill, pool, mpath, episode_kind)
            memory["ltm_file"] = str(mpath) if keep is not None else None
    ok = [r for r in rows_ if "error" not in r]
    per = {w: {**_figures([r for r in ok if r["writer"] == w]), "ltm": checks[w]} for w in sessions}
    reads = callable(getattr(skill, MEMORY_HOOK, None))
    out: dict[str, Any] = {
        "data": data_name,
        "recogniser": {"skill": f"{skill.name} {skill.version}", "reads_memory": reads, "memory_hook": MEMORY_HOOK,
                       "threshold": float(threshold),
                       "writer_independent": ("learned again after use_memory(None)" if reads else
                                              "the session's own reading: the recogniser reads no memory"),
                       **(recogniser or {})},
        "writers": len(sessions), "excluded_fitted_writer_characters": len(characters) - len(usable),
        "seed": seed, "limit_writers": limit_writers, "per_writer_limit": per_writer,
        "min_per_writer": min_per_writer, "warm_up": WARM_UP,
        "errors": [r for r in rows_ if "error" in r],
        **_figures(ok),
        "labelling_ms_p50": statistics.median(r["labelling_ms"] for r in ok) if ok else None,
        **(extra_figures(ok) if extra_figures is not None else {}),
        "memory_models": memory_models, "memory": memory,
        "labelling_ms_p50_with_memory": memory["labelling_ms_p50_listed_before"] if memory else None,
        "per_writer": per, "cache_dir": str(cache) if cache is not None else None, "ltm_files": ltm_files,
        "seconds": time.time() - t_start, "rows": rows_,
    }
    a, w = out["accuracy_first"], out["writer_independent_first"]
    out["first_vs_writer_independent"] = a - w if a is not None and w is not None else None
    if memory_models >= MEMORY_GOAL_MODELS:
        goals = {**goals, "labelling_ms_p50_with_memory": MEMORY_GOAL}
    out["goals_judged"] = {k: list(v) for k, v in goals.items()}
    out["judged"] = judge(out, goals)
    return out


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{v:.1%}"


def _goal_text(r: dict[str, Any], key: str, pct: bool = True) -> tuple[Any, ...]:
    """The goal column and its judgement of figure ``key`` (nothing when the caller set no goal for it)."""
    g = r["judged"].get(key)
    if g is None:
        return ("",)
    op, v = g["goal"].split()
    bound = f"{float(v):.1%}".replace("%", " %") if pct else f"{float(v):g}"
    return (f"{'≥' if op == '>=' else '≤'} {bound}", g["met"])


def rows(r: dict[str, Any]) -> list[tuple[Any, ...]]:
    """The table of :func:`run_sessions`' result: each goal of its ``judged`` judged from the same numbers."""
    rc = r["recogniser"]
    p50 = r["labelling_ms_p50"]
    first_goal = _goal_text(r, "first_vs_writer_independent")
    out = [
        ("recogniser measured", f"{rc.get('class', '').rsplit('.', 1)[-1] or 'reader'} of {rc['skill']} "
                                f"({'reads' if rc['reads_memory'] else 'reads no'} memory)", ""),
        ("sessions: writers / demonstrations", f"{r['writers']} / {r['n']} ({len(r['errors'])} not taught or "
                                               f"learned)", ""),
        ("whole session: right among the labels given", f"{_pct(r['accuracy'])} ({r['wrong']} wrong)",
         *_goal_text(r, "accuracy")),
    ]
    for case in ("upper", "lower"):
        if f"{case}_accuracy" in r:
            name = "capitals" if case == "upper" else "small letters"
            got = f"{_pct(r[f'{case}_accuracy'])} of {r[f'{case}_n']}"
            out += [(f"  {name}: right among the labels given", got, *_goal_text(r, f"{case}_accuracy")),
                    (f"  {name}: the same, either case", _pct(r[f"{case}_accuracy_either_case"]),
                     *_goal_text(r, f"{case}_accuracy_either_case"))]
    out += [
        ("whole session: right of all (a question is not right)", _pct(r["right_of_all"]), ""),
        ("first demonstration of each class", f"{_pct(r['accuracy_first'])} of {r['n_first']}", ""),
        ("  the same, writer-independent reading (no memory)", _pct(r["writer_independent_first"]),
         *(("first not below it", first_goal[1]) if len(first_goal) > 1 else ("",))),
        ("writer-independent reading, all demonstrations", _pct(r["writer_independent"]), ""),
        ("after the writer's first correction", f"{_pct(r['accuracy_after_first_correction'])} of "
                                               f"{r['n_after_first_correction']}", ""),
        ("on a class corrected before in the session", f"{_pct(r['accuracy_class_corrected_before'])} of "
                                                     f"{r['n_class_corrected_before']}", ""),
        ("corrections: wrong labels + questions", f"{r['corrections']} = {r['wrong']} + {r['questions']}", ""),
        (f"corrections per {PER} demonstrations after the first {WARM_UP}",
         f"- (no session is longer than {WARM_UP})" if r["corrections_per_50_after_ten"] is None else
         f"{r['corrections_per_50_after_ten']:.2f} ({r['corrections_after_ten']} in {r['n_after_ten']})",
         *_goal_text(r, "corrections_per_50_after_ten", pct=False)),
        ("labelling p50", "-" if p50 is None else f"{p50:.0f} ms", *_goal_text(r, "labelling_ms_p50", pct=False)),
    ]
    m = r.get("memory")
    if m:
        itself = m["labelling_ms_p50_view_lists_itself"]
        out += [(f"labelling p50 with {m['models_in_file']} models in memory (listed before, as the executive)",
                 f"{m['labelling_ms_p50_listed_before']:.1f} ms ({m['right']} of {m['readings']} right)",
                 *_goal_text(r, "labelling_ms_p50_with_memory", pct=False)),
                ("  the same, the core's LtmMemoryView listing them itself",
                 "-" if itself is None else f"{itself:.1f} ms", ""),
                (f"  first reading (places all {m['models']} models)", f"{m['first_reading_ms']:.0f} ms", "")]
    return out


def writer_table(r: dict[str, Any]) -> Any:
    """Per writer, as a rich Table: demonstrations, accuracy, first demonstrations, corrections."""
    from rich.table import Table

    t = Table(title=f"per writer: right among labels given; first of each class; after the first correction; "
                    f"wrong, asked; corrections per {PER} after the first {WARM_UP}")
    for c in ("writer", "n", "right", "first", "after", "wrong", "asked", f"/{PER}"):
        t.add_column(c, justify="left" if c == "writer" else "right", no_wrap=c == "writer")
    for w, f in r["per_writer"].items():
        p = f["corrections_per_50_after_ten"]
        t.add_row(w, str(f["n"]), _pct(f["accuracy"]), _pct(f["accuracy_first"]),
                  _pct(f["accuracy_after_first_correction"]), str(f["wrong"]), str(f["questions"]),
                  "-" if p is None else f"{p:.2f}")
    return t


#: the session's demonstrations are grouped in bins this long for :func:`plots` (the last bin holds the rest)
PLOT_BIN = 10
PLOT_BINS = 10


def by_position(r: dict[str, Any]) -> dict[str, list[Any]]:
    """Corrections per :data:`PER` demonstrations by position in the session (bins of :data:`PLOT_BIN`, pooled
    over writers; the last bin holds every later one): how a session goes as the person teaches on."""
    bins: list[list[dict[str, Any]]] = [[] for _ in range(PLOT_BINS)]
    for x in r["rows"]:
        if "error" not in x:
            bins[min(x["index"] // PLOT_BIN, PLOT_BINS - 1)].append(x)
    starts = [i * PLOT_BIN + 1 for i in range(PLOT_BINS)]
    return {"from": starts, "n": [len(b) for b in bins],
            "corrections_per_50": [PER * sum(x["correction"] for x in b) / len(b) if b else None for b in bins],
            "wrong_per_50": [PER * sum(x["wrong"] for x in b) / len(b) if b else None for b in bins]}


def plots(r: dict[str, Any]) -> dict[str, Any]:
    """``sessions_by_position``: corrections (and wrong labels) per 50 demonstrations against the position in the
    session, with the goal; a recogniser that learns from corrections bends it down."""
    import matplotlib.pyplot as plt

    p = by_position(r)
    keep = [i for i, n in enumerate(p["n"]) if n]
    if not keep:
        return {}
    x = [p["from"][i] for i in keep]
    labels = [f"{p['from'][i]}-{p['from'][i] + PLOT_BIN - 1}" if i < PLOT_BINS - 1 else f"{p['from'][i]}+"
              for i in keep]
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.plot(x, [p["corrections_per_50"][i] for i in keep], "o-", label="corrections (wrong labels + questions)")
    ax.plot(x, [p["wrong_per_50"][i] for i in keep], "s--", label="wrong labels")
    goal = r.get("goals_judged", {}).get("corrections_per_50_after_ten")
    if goal is not None:
        ax.axhline(goal[1], color="tab:green", lw=1, ls=":", label=f"goal after the first {WARM_UP}: ≤ {goal[1]:g}")
    for xi, i in zip(x, keep):
        ax.annotate(str(p["n"][i]), (xi, 0), textcoords="offset points", xytext=(0, 3), ha="center", fontsize=7,
                    color="0.4")
    ax.set_xticks(x, labels, rotation=30, fontsize=8)
    ax.set_xlabel(f"demonstration in the session (bins of {PLOT_BIN}; how many above the axis)")
    ax.set_ylabel(f"per {PER} demonstrations")
    rc = r["recogniser"]
    ax.set_title(f"{r['writers']} sessions, {rc.get('class', rc['skill']).rsplit('.', 1)[-1]} "
                 f"({'reads' if rc['reads_memory'] else 'reads no'} memory)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    return {"sessions_by_position": fig}
