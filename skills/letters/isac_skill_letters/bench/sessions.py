"""``isac bench letters-sessions`` (``isac bench sessions --data FILE`` on a file of letters): teaching sessions
of letters as a person gives them, corrections included (issue 28).

The handwriting library's engine (:mod:`isac_handwriting.bench.sessions`, the digits' too) with the letters: the
letters skill (reading with memory, :meth:`LettersSkill.use_memory`), the writers its letter reader was fitted or
calibrated on left out (``LetterReader.training_writers``: on the development files, the held-out writers
remain), each letter taught as the letter teacher guides the arm (:func:`~isac_skill_letters.teacher.paced`, 40 mm
tall), the episodes stored as ``letter_demonstration``. Beside the pooled figures, per case: right among the
labels given, and right in either case (a ``c`` read ``C``). A writer who wrote both cases teaches their
capitals first, then their small letters, each in a random order (:func:`one_case_after_the_other`: as a teacher
teaches them, and as the letters bench teaches one file a session; the skill takes the case of the letters just
taught as the context of the next). :data:`GOALS` are issue 28's letter goals; a file of one case judges that
case's.

The module imports numpy only at its top.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["GOALS", "bench_sessions", "case_figures", "one_case_after_the_other"]

#: issue 28's letter goals over the session, per case (judged on the cases the file holds), and labelling
GOALS: dict[str, dict[str, tuple[str, float]]] = {
    "upper": {"upper_accuracy": (">=", 0.97)},
    "lower": {"lower_accuracy": (">=", 0.96), "lower_accuracy_either_case": (">=", 0.97)},
    "any": {"labelling_ms_p50": ("<=", 50.0)},
}
#: what the letter teacher does to a letter before it guides the arm along it (part of the cache key)
_PACE = {"teacher": "letters", "paced_size_mm": 40.0}


def case_figures(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per case of the taught letter: ``<case>_n``, ``<case>_accuracy`` (right among the labels given) and
    ``<case>_accuracy_either_case`` (the label right in either case), for the cases ``rows`` hold."""
    out: dict[str, Any] = {}
    for case, sel in (("upper", [r for r in rows if r["label"].isupper()]),
                      ("lower", [r for r in rows if r["label"].islower()])):
        if not sel:
            continue
        given = [r for r in sel if not r["question"]]
        out[f"{case}_n"] = len(sel)
        out[f"{case}_questions"] = len(sel) - len(given)
        out[f"{case}_accuracy"] = sum(r["right"] for r in given) / len(given) if given else None
        out[f"{case}_accuracy_either_case"] = (sum(r["right_either_case"] for r in given) / len(given)
                                               if given else None)
    return out


def one_case_after_the_other(session: list[Any]) -> list[Any]:
    """A writer's shuffled letters, capitals first, each case in the order it was shuffled into."""
    return [d for d in session if d.label.isupper()] + [d for d in session if not d.label.isupper()]


def _prepare(d: Any) -> Any:
    from isac_handwriting.strokes import character_from_record

    from isac_skill_letters.teacher import MAX_PEN_MM_S, paced

    return character_from_record(paced(d.to_record(), size_mm=_PACE["paced_size_mm"], max_mm_s=MAX_PEN_MM_S), d.id)


def bench_sessions(data: str | Path | None = None, *, limit_writers: int | None = None,
                   per_writer: int | None = None, min_per_writer: int = 1, seed: int = 0, body: Any = None,
                   cache_dir: str | Path | None = "default", keep: str | Path | None = None,
                   skill: Any = None, memory_models: int = 0, progress: bool = True) -> dict[str, Any]:
    """A session per writer of ``data`` (a file of letters; default: the shipped held-out letters) whom the letter
    reader was not fitted on, of at least ``min_per_writer`` letters; ``skill`` (default: a
    :class:`~isac_skill_letters.skill.LettersSkill`) is measured. The options are the digits' (see
    :func:`isac_handwriting.bench.sessions.run_sessions`). JSON-able."""
    from isac_handwriting.bench.sessions import run_sessions
    from isac_handwriting.strokes import load_characters

    from isac_skill_letters.skill import LettersSkill
    from isac_skill_letters.teacher import DEFAULT_LETTERS, MAX_PEN_MM_S

    skill = skill if skill is not None else LettersSkill()
    reader = skill.reader
    letters = load_characters(data if data is not None else DEFAULT_LETTERS)
    cases = {"upper" if d.label.isupper() else "lower" for d in letters}
    goals = {k: v for case in sorted(cases) for k, v in GOALS[case].items()} | GOALS["any"]
    return run_sessions(letters, skill, fitted=reader.training_writers, threshold=skill._threshold(), goals=goals,
                        data_name=str(data) if data is not None else "the shipped held-out letters", body=body,
                        teacher="letters", episode_kind=skill.episode_kinds[0], prepare=_prepare,
                        prepare_params={**_PACE, "max_mm_s": MAX_PEN_MM_S}, limit_writers=limit_writers,
                        per_writer=per_writer, min_per_writer=min_per_writer, seed=seed, cache_dir=cache_dir,
                        keep=keep, extra_figures=case_figures, arrange=one_case_after_the_other,
                        memory_models=memory_models, progress=progress,
                        recogniser={"class": f"{type(reader).__module__}.{type(reader).__qualname__}",
                                    "reader_file": getattr(reader, "path_", None),
                                    "memory_space": getattr(skill, "memory_space", None)})
