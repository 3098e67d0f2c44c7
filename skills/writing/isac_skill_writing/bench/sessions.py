"""``isac bench sessions``: teaching sessions as a person gives them, corrections included (issue 28).

The engine is the handwriting library's (:mod:`isac_handwriting.bench.sessions`, which the letters skill's
sessions run on too); this module gives it the digits: the writing skill, its recogniser's fitted writers and
threshold, the digit teacher's episodes and :data:`GOALS`.

The session, its corrections, its figures and the memory hook are the engine's (its docstring says how each is
done): every writer of the file whom no part of the recogniser was fitted on (the writer split ``isac bench
labelling`` enforces: ``Recogniser.training_writers``) gives one session of their digits. :data:`GOALS` are the
issue's digit goals.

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
                   skill: Any = None, memory_models: int = 0, progress: bool = True) -> dict[str, Any]:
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
                        keep=keep, memory_models=memory_models, progress=progress,
                        recogniser={"class": f"{type(rec).__module__}.{type(rec).__qualname__}",
                                    "use_tesseract": bool(getattr(skill, "use_tesseract", use_tesseract))})
