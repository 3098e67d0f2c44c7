"""``isac bench sessions``: teaching sessions as a person gives them, corrections included (issue 28).

The engine is the handwriting library's (:mod:`isac_handwriting.bench.sessions`, which the letters skill's
sessions run on too); this module gives it the digits: the writing skill, its recogniser's fitted writers and
threshold, the digit teacher's episodes and :data:`GOALS`.

For every writer of the file whom no part of the recogniser was fitted on (the writer split
``isac bench labelling`` enforces: ``Recogniser.training_writers``), one session: the writer's digits in a random
order (seeded per writer, so a writer's session is the same whatever ``limit_writers``), each

1. taught through the arm (:func:`isac_handwriting.teaching.teach`, in this process, as the labelling bench does;
   the demonstrations the arm gives are cached by sample id, strokes, body and teaching parameters under a
   cache dir, ``~/.cache/isac/demonstrations`` by default, so a second run does not teach again);
2. stored and learned as the group does it: the episode in the session's own SQLite long-term memory (a real
   :class:`~isac_arch.memory.ltm.LtmStore` file, one per session) with the person's name in its meta, then
   :meth:`WritingSkill.learn`, its behaviour model, its semantic label and the episode's label, as the encoder
   and the central executive store them;
3. labelled by the robot; a wrong label is corrected as a person would, through the path of ``isac memory
   relabel`` on the file (:meth:`LtmStore.relabel` of the model; then, as the executive does on
   ``label_changed``, its episode and a semantic entry of ``source: person``). A missing label (a question the
   robot asks, its confidence below its threshold) is answered the same way and counted as a correction the
   person had to make, not as an error.

Figures (per writer too): the accuracy of the session (right among the labels the robot gave; questions are
not errors, ``right_of_all`` counts them as not right), of the first demonstration of each class (the
writer-independent case), after the writer's first correction, and on the classes already corrected once;
corrections (wrong labels and questions) per 50 demonstrations after the first ten; labelling p50 (the skill's
own ``timings_ms.labelling_ms``). :data:`GOALS` are the issue's digit goals.

The memory hook. A recogniser that reads long-term memory is measured by the same bench: before each
demonstration is learned, a skill that has a method named :data:`MEMORY_HOOK` (``use_memory``) is given
``use_memory(SessionMemory(store, person, skill))``, the session's memory as it stands (every earlier
demonstration of this person, labelled or corrected); the same demonstration is then learned again after
``use_memory(None)``, which is the writer-independent reading the ``--check`` compares the first demonstrations
with. A skill without the method (the writing skill before it read memory, issue 28) is measured as it is:
its one reading is both, and the result says so (``recogniser.reads_memory``).

The module imports numpy only at its top (``isac --help`` lists its verb,
:func:`isac_skill_writing.bench.sessions_cmd`, and must not import the learning stack).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from isac_handwriting.bench.sessions import (MEMORY_HOOK, PER, WARM_UP, SessionMemory, by_position,
                                             default_cache_dir, plots, rows, writer_table)

__all__ = ["GOALS", "MEMORY_HOOK", "PER", "WARM_UP", "SessionMemory", "bench_sessions", "by_position",
           "default_cache_dir", "plots", "rows", "writer_table"]

#: the issue's digit goals (issue 28), judged here: ``first_vs_writer_independent`` is the first demonstrations'
#: accuracy minus the writer-independent reading's on the same demonstrations (not below: >= 0)
GOALS: dict[str, tuple[str, float]] = {
    "accuracy": (">=", 0.99),
    "corrections_per_50_after_ten": ("<=", 1.0),
    "first_vs_writer_independent": (">=", 0.0),
}


def bench_sessions(data: str | Path | None = None, *, limit_writers: int | None = None,
                   per_writer: int | None = None, min_per_writer: int = 1, seed: int = 0,
                   use_tesseract: bool = True, body: Any = None,
                   cache_dir: str | Path | None = "default", keep: str | Path | None = None,
                   skill: Any = None, progress: bool = True) -> dict[str, Any]:
    """A session per writer of ``data`` (default: the shipped subset) no part of the recogniser was fitted on
    (of at least ``min_per_writer`` digits).

    ``cache_dir``: where the arm's demonstrations are cached (``"default"``: :func:`default_cache_dir`; None:
    teach every one); ``keep``: a folder to keep each session's LTM file in (default: a temporary one, removed);
    ``skill``: the skill measured (default the writing skill of ``body``, ``use_tesseract`` as given): one with a
    :data:`MEMORY_HOOK` is given each session's memory.
    Returns the pooled figures (see the module), ``per_writer``, ``judged`` (:data:`GOALS`), ``recogniser`` (what
    was measured) and a row per demonstration. JSON-able."""
    from isac_arch.body.physics import BodyPhysics
    from isac_handwriting.bench.sessions import run_sessions
    from isac_handwriting.strokes import load_characters

    from isac_skill_writing.skill import WritingSkill

    if skill is None:
        skill = WritingSkill({"use_tesseract": use_tesseract}, body=BodyPhysics.of(body).spec)
    rec = skill.recogniser
    return run_sessions(load_characters(data), skill, fitted=rec.training_writers, threshold=rec.threshold_,
                        goals=GOALS, data_name=str(data) if data is not None else "the shipped subset", body=body,
                        teacher="digits", episode_kind="demonstration", limit_writers=limit_writers,
                        per_writer=per_writer, min_per_writer=min_per_writer, seed=seed, cache_dir=cache_dir,
                        keep=keep, progress=progress,
                        recogniser={"class": f"{type(rec).__module__}.{type(rec).__qualname__}",
                                    "use_tesseract": bool(getattr(skill, "use_tesseract", use_tesseract))})
