"""``isac bench letters-labelling`` and ``isac bench letters-writing``: the letters' goals (issue 17), measured;
``isac bench letters-sessions``: teaching sessions with corrections (issue 28, :mod:`.sessions`).

Labelling: letters of writers the letter reader never saw (checked by the ``writer`` field against the ones the
file records), taught through the simulated arm in one process by the functions the agents call
(:func:`isac_handwriting.teaching.teach`, :meth:`LettersSkill.learn`), one file (one case) a session, as a
teacher would teach capitals, then small letters: the skill may take the case of the letters just taught as
the context of a letter whose cases are one shape. Reported beside it: the reader's shape alone (no context),
and the case-insensitive accuracy.

Writing: a running group is taught the letters of some words and writes them; each letter's ink on the page
is read back from the page's picture by an offline picture reader trained on other writers (the writing
skill's :func:`~isac_handwriting.reading.picture.train_picture_reader`), beside the same reader on the
teacher's own demonstration: the share of letters read as their demonstrations are read is the goal.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Annotated, Any, Optional

import numpy as np
import typer

from isac_arch.bench.registry import Row, at_least, at_most
from isac_arch.cli.bench import CheckOpt
from isac_arch.cli.common import fail

__all__ = ["BENCHMARKS", "GOALS", "bench_labelling", "bench_writing", "labelling_cmd", "sessions_cmd", "writing_cmd"]

DEFAULT_WORDS = "ISAC,robot"


#: issue 17's goals, on writers never seen
GOALS = {"upper_exact": (">=", 0.95), "lower_exact": (">=", 0.92), "lower_either_case": (">=", 0.95),
         "unlabelled": ("<=", 0.03), "median_labelling_ms": ("<=", 150.0), "read_as_demo": (">=", 0.97)}


def _episode(key: str, theta: np.ndarray, contact: np.ndarray) -> Any:
    from isac_arch.skills import Episode

    return Episode(id=key, kind="letter_demonstration", meta={},
                   arrays={"theta": theta, "contact": contact, "force": np.zeros(len(theta))})


def bench_labelling(data: list[Path] | None = None, *, limit: int = 104, seed: int = 0,
                    taught: Path | None = None, progress: bool = True) -> dict[str, Any]:
    """Teach ``limit`` letters of each file (stratified by label) of unseen writers; learn and label each."""
    from isac_handwriting.bench import progress_bar
    from isac_handwriting.strokes import stratified
    from isac_handwriting.strokes import character_from_record, load_characters, teacher_path
    from isac_handwriting.build.taught import load_taught
    from isac_handwriting.teaching import UnreachablePathError, teach

    from isac_skill_letters.alphabet import TWINS, fold
    from isac_skill_letters.skill import LettersSkill
    from isac_skill_letters.build.subset import letter_files
    from isac_skill_letters.teacher import paced

    files = data or letter_files()
    cached = load_taught(taught) if taught is not None and Path(taught).exists() else {}
    out: dict[str, Any] = {"files": [str(f) for f in files], "rows": []}
    ph = None
    for f in files:
        skill = LettersSkill()  # one teaching session a file
        seen = skill.reader.training_writers
        letters = [d for d in load_characters(f) if d.writer not in seen and sum(len(s) for s in d.strokes) >= 5]
        excluded = sum(1 for d in load_characters(f) if d.writer in seen)
        if cached:
            letters = [d for d in letters if d.id in cached] or letters
        sample = stratified(letters, limit, seed)
        assert not ({d.writer for d in sample} & seen)
        with progress_bar(f"teach, learn, label ({Path(f).name})", len(sample), progress) as advance:
            for d in sample:
                if d.id in cached:
                    theta, contact = cached[d.id]
                else:
                    from isac_arch.body.physics import BodyPhysics
                    from isac_handwriting.teaching import reach_centre_mm

                    ph = ph or BodyPhysics.of()
                    ph.reset()
                    try:
                        ep = teach(ph, teacher_path(character_from_record(paced(d.to_record()), d.id),
                                                    at=reach_centre_mm(ph.spec)))
                    except UnreachablePathError as exc:
                        out["rows"].append({"id": d.id, "label": d.label, "error": str(exc)})
                        continue
                    theta, contact = ep.theta(), np.asarray(ep.contact, bool)
                try:
                    L = skill.learn(_episode(d.id, theta, contact))
                except Exception as exc:  # a demonstration that cannot be learned is a result too
                    out["rows"].append({"id": d.id, "label": d.label, "writer": d.writer, "error": str(exc)})
                    continue
                rec = L.meta["recognised"]
                out["rows"].append({"id": d.id, "writer": d.writer, "file": Path(f).name, "label": d.label,
                                    "found": L.label, "shape": rec["best"], "confidence": L.confidence,
                                    "case_from": L.meta["case_from"],
                                    "labelling_ms": L.meta["timings_ms"]["labelling_ms"],
                                    "learning_ms": L.meta["timings_ms"]["knowledge_ms"]
                                    + L.meta["timings_ms"]["motion_ms"]})
                advance()
        out.setdefault("excluded_fitted_writer_letters", {})[Path(f).name] = excluded
    ok = [r for r in out["rows"] if "error" not in r]
    for name, sel in (("upper", [r for r in ok if r["label"].isupper()]), ("lower", [r for r in ok if r["label"].islower()])):
        n = max(len(sel), 1)
        out[f"{name}_n"] = len(sel)
        out[f"{name}_exact"] = sum(r["found"] == r["label"] for r in sel) / n if sel else float("nan")
        out[f"{name}_shape_exact"] = sum(r["shape"] == r["label"] for r in sel) / n if sel else float("nan")
        out[f"{name}_either_case"] = sum(fold(r["found"]) == fold(r["label"]) for r in sel) / n if sel else float("nan")
        # the capital I and the small l are one shape: counted as one here
        out[f"{name}_either_case_I_l"] = sum(r["found"] is not None and (fold(r["found"]) == fold(r["label"])
                                                                       or TWINS.get(r["found"]) == r["label"])
                                             for r in sel) / n if sel else float("nan")
        out[f"{name}_unlabelled"] = sum(r["found"] is None for r in sel) / n if sel else float("nan")
    out["n"], out["n_learned"] = len(out["rows"]), len(ok)
    out["writers"] = len({r["writer"] for r in ok})
    out["unlabelled"] = sum(r["found"] is None for r in ok) / max(len(ok), 1)
    out["accuracy_labelled"] = sum(r["found"] == r["label"] for r in ok if r["found"] is not None) / \
        max(sum(r["found"] is not None for r in ok), 1)
    out["case_from_context"] = sum(r["case_from"] == "context" for r in ok) / max(len(ok), 1)
    out["median_labelling_ms"] = statistics.median(r["labelling_ms"] for r in ok) if ok else float("nan")
    out["p95_labelling_ms"] = float(np.percentile([r["labelling_ms"] for r in ok], 95)) if ok else float("nan")
    out["median_learning_ms"] = statistics.median(r["learning_ms"] for r in ok) if ok else float("nan")
    confusions: dict[str, int] = {}
    for r in ok:
        if r["found"] != r["label"]:
            k = f"{r['label']}->{r['found']}"
            confusions[k] = confusions.get(k, 0) + 1
    out["confusions"] = dict(sorted(confusions.items(), key=lambda kv: -kv[1])[:20])
    return out


def labelling_rows(r: dict[str, Any]) -> list[Row]:
    rows = []
    for case in ("upper", "lower"):
        if not r.get(f"{case}_n"):
            continue
        rows += [Row(f"{case}-case letters (n = {r[f'{case}_n']})", "", ""),
                 Row("  exact (with the session's case context)", f"{r[f'{case}_exact']:.3f}",
                     *( (f">= {GOALS[f'{case}_exact'][1]}", at_least(r[f"{case}_exact"], GOALS[f"{case}_exact"][1]))
                        if f"{case}_exact" in GOALS else ("", None))),
                 Row("  exact, the shape alone (no context)", f"{r[f'{case}_shape_exact']:.3f}"),
                 Row("  case-insensitive", f"{r[f'{case}_either_case']:.3f}",
                     *((f">= {GOALS[f'{case}_either_case'][1]}",
                        at_least(r[f"{case}_either_case"], GOALS[f"{case}_either_case"][1]))
                       if f"{case}_either_case" in GOALS else ("", None))),
                 Row("  case-insensitive, I and l one shape", f"{r[f'{case}_either_case_I_l']:.3f}"),
                 Row("  unlabelled", f"{r[f'{case}_unlabelled']:.3f}")]
    rows += [Row("unlabelled, all", f"{r['unlabelled']:.3f}", "<= 0.03", at_most(r["unlabelled"], 0.03)),
             Row("accuracy of the labelled", f"{r['accuracy_labelled']:.3f}"),
             Row("case taken from the session's context", f"{r['case_from_context']:.3f}"),
             Row("median labelling time, ms", f"{r['median_labelling_ms']:.1f}", "<= 150",
                 at_most(r["median_labelling_ms"], 150.0)),
             Row("95th percentile labelling time, ms", f"{r['p95_labelling_ms']:.1f}"),
             Row("median learning time (both models), ms", f"{r['median_learning_ms']:.0f}"),
             Row("writers (none the reader saw)", str(r["writers"])),
             Row("most frequent confusions", ", ".join(f"{k} x{v}" for k, v in list(r["confusions"].items())[:8]))]
    return rows


def labelling_cmd(
    data: Annotated[Optional[list[Path]], typer.Option(help="Letters in the shared format (repeatable; default: "
                                                            "the shared capitals and small letters)")] = None,
    limit: Annotated[int, typer.Option(help="Letters of each file (stratified by label)")] = 104,
    seed: Annotated[int, typer.Option()] = 0,
    taught: Annotated[Optional[Path], typer.Option(help="Demonstrations taught before (build_reader's cache "
                                                        "format): the letters are drawn among them")] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    check: CheckOpt = False,
) -> None:
    """Teach letters of unseen writers through the arm, learn and label each: exact and case-insensitive accuracy."""
    from isac_arch.cli.bench import report

    if limit < 1:
        fail(f"--limit must be at least 1, got {limit}", code=2)
    for p in data or []:
        if not p.is_file():
            fail(f"--data {p}: no such file", code=2)
    try:
        r = bench_labelling(data, limit=limit, seed=seed, taught=taught, progress=not json_)
    except FileNotFoundError as exc:
        fail(str(exc), code=2)
    report("letters labelled through the simulated arm", r, labelling_rows(r), json_, check)


# ------------------------------------------------------------------------------------------------ writing
def bench_writing(words: list[str], *, data_dir: Path, per_label: int = 400, pacing: str = "fast",
                  data: Path | None = None, progress: Any = print) -> dict[str, Any]:
    """Teach the letters of ``words`` through a running group, write each word, read every letter back."""
    from isac_handwriting.reading.picture import picture_of, train_picture_reader

    from isac_skill_letters.demo import correct, page_op, say, teach_letters
    from isac_skill_letters.build.subset import letter_files

    from isac_arch.testing import running_group

    t0 = time.time()
    readers = {}
    for f in letter_files():
        readers["upper" if "1b" in f.name else "lower"] = train_picture_reader(f, per_label=per_label)[0]
    progress(f"picture readers trained ({time.time() - t0:.0f} s)")
    rows: list[dict[str, Any]] = []
    out: dict[str, Any] = {"words": words, "rows": rows, "commands": []}
    with running_group(data_dir / "letters-bench-run", data_dir=data_dir,
                       overrides={"agents.actuator.params.pacing": pacing}) as g:
        needed = list(dict.fromkeys(ch for w in words for ch in w))
        taught = teach_letters(g, needed, progress=progress, data=data)
        out["labelled_right"] = sum(r["found"] == r["taught"] for r in taught)
        out["corrected"] = [f"{r['found']}->{r['taught']}" for r in correct(g, taught)]
        by_letter = {r["taught"]: r for r in taught}
        page_op(g, "clear")
        for w in words:
            ok, text, resp = say(g, f"write {w}")
            if not ok and "does not fit on the page" in text:  # a full page: a new one, as a person would
                page_op(g, "clear")
                ok, text, resp = say(g, f"write {w}")
            out["commands"].append({"word": w, "ok": ok, "answer": text})
            progress(f"write {w}: {'ok' if ok else text}")
            if not ok:
                continue
            res = (resp.get("results") or [{}])[-1]
            read = ((res.get("outcome") or {}).get("read_back")) or []
            strokes = [np.asarray(s, float) for s in page_op(g, "read").get("strokes", [])]
            for d in read:
                ch = d["letter"]
                reader = readers["upper" if ch.isupper() else "lower"]
                teacher = by_letter.get(ch, {}).get("strokes") or []
                mine = [s for s in strokes if _in_box(s, d["box_mm"])]
                got = str(reader.predict([picture_of(mine)])[0]) if mine else None
                demo = str(reader.predict([picture_of(teacher)])[0]) if teacher else None
                rows.append({"word": w, "letter": ch, "read_page": got, "read_demo": demo,
                             "read_by_skill": d.get("read")})
    n = max(len(rows), 1)
    out["letters_written"] = len(rows)
    out["read_as_demo"] = sum(r["read_page"] == r["read_demo"] for r in rows) / n if rows else float("nan")
    out["read_as_letter"] = sum(r["read_page"] == r["letter"] for r in rows) / n if rows else float("nan")
    out["demo_read_as_letter"] = sum(r["read_demo"] == r["letter"] for r in rows) / n if rows else float("nan")
    out["commands_written"] = sum(c["ok"] for c in out["commands"])
    out["seconds"] = time.time() - t0
    return out


def _in_box(stroke: np.ndarray, box: list[float], pad: float = 3.0) -> bool:
    c = stroke.mean(0)
    return box[0] - pad <= c[0] <= box[2] + pad and box[1] - pad <= c[1] <= box[3] + pad


def writing_rows(r: dict[str, Any]) -> list[Row]:
    return [Row("words written", f"{r['commands_written']}/{len(r['words'])}", str(len(r["words"])),
                r["commands_written"] == len(r["words"])),
            Row("letters written", str(r["letters_written"])),
            Row("letters taught, labelled right by the robot", f"{r['labelled_right']}/{r['labelled_right'] + len(r['corrected'])}"),
            Row("corrected by the teacher", ", ".join(r["corrected"]) or "none"),
            Row("page read as the demonstration reads (picture reader)", f"{r['read_as_demo']:.3f}", ">= 0.97",
                at_least(r["read_as_demo"], 0.97)),
            Row("page read as the commanded letter", f"{r['read_as_letter']:.3f}"),
            Row("demonstration read as its letter", f"{r['demo_read_as_letter']:.3f}")]


def writing_cmd(
    words: Annotated[Optional[str], typer.Option(help="Comma-separated words to write (default: ISAC,robot; with "
                                                      "--data, those of them its letters can write)")] = None,
    data: Annotated[Optional[Path], typer.Option(help="Letters in the shared format the teacher demonstrates (the "
                                                      "most typical of each; default: the shipped held-out ones)")] = None,
    data_dir: Annotated[Optional[Path], typer.Option(help="Where the group keeps its memory (default: a "
                                                          "temporary folder)")] = None,
    per_label: Annotated[int, typer.Option(help="Pictures of each letter the offline reader trains on")] = 400,
    pacing: Annotated[str, typer.Option(help="The arm's pacing: fast or realtime")] = "fast",
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    check: CheckOpt = False,
) -> None:
    """Teach the letters of some words through a running group, write the words, read each letter back."""
    import tempfile

    from isac_arch.cli.bench import report

    ws = [w.strip() for w in (words or DEFAULT_WORDS).split(",") if w.strip()]
    if not ws or not all(w.isalpha() and w.isascii() for w in ws):
        fail(f"--words wants comma-separated words of letters a-z/A-Z, got {words!r}", code=2)
    if pacing not in ("fast", "realtime"):
        fail(f"--pacing is fast or realtime, not {pacing!r}", code=2)
    if per_label < 1:
        fail(f"--per-label must be at least 1, got {per_label}", code=2)
    if data is not None:
        if not data.is_file():
            fail(f"--data {data}: no such file", code=2)
        from isac_handwriting.strokes import iter_records

        has = {str(r.get("label")) for r in iter_records(data)}
        if words is None:  # a file of one case (the shared capitals, or small letters): the default words it can teach
            ws = [w for w in ws if set(w) <= has] or ws
        lacking = sorted({ch for w in ws for ch in w} - has)
        if lacking:
            fail(f"--data {data} has no {', '.join(lacking)} to teach {', '.join(ws)}: give --words its letters "
                 f"can write", code=2)
    with tempfile.TemporaryDirectory() as tmp:
        r = bench_writing(ws, data_dir=data_dir or Path(tmp), per_label=per_label, data=data, pacing=pacing,
                          progress=(lambda s: None) if json_ else (lambda s: typer.echo(s, err=True)))
    report("letters written as words, read back from the page", r, writing_rows(r), json_, check)


def sessions_cmd(
    data: Annotated[Optional[Path], typer.Option(help="Letters in the shared format (default: the shipped held-out "
                                                      "letters)")] = None,
    limit_writers: Annotated[Optional[int], typer.Option("--limit-writers", help="At most N writers (a seeded "
                                                         "draw)")] = None,
    per_writer: Annotated[Optional[int], typer.Option("--per-writer", help="At most N demonstrations per "
                                                      "writer (the first of their session)")] = None,
    min_per_writer: Annotated[int, typer.Option("--min-per-writer", help="Only writers of at least N letters")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the writers' draw and of each session's order")] = 0,
    cache: Annotated[Optional[Path], typer.Option(help="Cache of the arm's demonstrations (default "
                                                  "~/.cache/isac/demonstrations)")] = None,
    no_cache: Annotated[bool, typer.Option("--no-cache", help="Teach every demonstration through the arm")] = False,
    keep: Annotated[Optional[Path], typer.Option(help="Keep each session's LTM file in this folder")] = None,
    memory_models: Annotated[int, typer.Option("--memory-models", help="After the sessions, label 60 more "
                                               "demonstrations with N of their models in one person's LTM file "
                                               "(0: not)")] = 0,
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    check: CheckOpt = False,
) -> None:
    """Teaching sessions of letters as a person gives them: each unseen writer's letters in a random order, taught
    through the arm, labelled (with the person's models in memory), corrected when wrong through `isac memory
    relabel`'s path: accuracy of the session per case, of the first demonstration of each letter, corrections."""
    from isac_arch.cli.bench import report

    from .sessions import bench_sessions
    from isac_handwriting.bench.sessions import rows, writer_table

    for name, v in (("--limit-writers", limit_writers), ("--per-writer", per_writer),
                    ("--min-per-writer", min_per_writer)):
        if v is not None and v < 1:
            fail(f"{name} must be at least 1; got {v}", code=2)
    if memory_models < 0:
        fail(f"--memory-models must be at least 0; got {memory_models}", code=2)
    if data is not None and not data.is_file():
        fail(f"--data {data}: no such file", code=2)
    if keep is not None and keep.exists() and not keep.is_dir():
        fail(f"--keep {keep}: not a folder", code=2)
    try:
        r = bench_sessions(data, limit_writers=limit_writers, per_writer=per_writer, min_per_writer=min_per_writer,
                           seed=seed, cache_dir=None if no_cache else cache if cache is not None else "default",
                           keep=keep, memory_models=memory_models, progress=True)
    except ValueError as exc:
        fail(str(exc), code=2)
        return
    if not json_:
        from rich.console import Console

        Console().print(writer_table(r))
    report(f"teaching sessions of letters with corrections (issue 28; {r['seconds']:.0f} s)", r, rows(r), json_,
           check)


def _specs() -> list[Any]:
    from isac_arch.bench.registry import Benchmark

    from isac_skill_letters.alphabet import LETTERS

    def labelling(**kw: Any) -> dict[str, Any]:
        return bench_labelling(**{"progress": False, **kw})

    def writing(**kw: Any) -> dict[str, Any]:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            return bench_writing(**{"words": ["ISAC", "robot"], "data_dir": Path(tmp), "progress": lambda s: None,
                                    **kw})

    def sessions(**kw: Any) -> dict[str, Any]:
        from .sessions import bench_sessions

        return bench_sessions(**{"progress": False, **kw})

    def sessions_rows(r: dict[str, Any]) -> list[Row]:
        from isac_handwriting.bench.sessions import rows

        return [Row(*x) for x in rows(r)]

    def sessions_plots(r: dict[str, Any]) -> dict[str, Any]:
        from isac_handwriting.bench.sessions import plots

        return plots(r)

    # `isac bench labelling|writing|sessions --data FILE` on a file of letters run these
    return [Benchmark("letters-sessions", "Teaching sessions of letters with corrections (unseen writers)", sessions,
                      sessions_rows, {"min_per_writer": 20}, issue="28", plots=sessions_plots, serves="sessions",
                      labels=frozenset(LETTERS)),
            Benchmark("letters-labelling", "letters labelled through the simulated arm", labelling, labelling_rows,
                      {"limit": 104}, issue="17", serves="labelling", labels=frozenset(LETTERS)),
            Benchmark("letters-writing", "letters written as words, read back from the page", writing, writing_rows,
                      {}, issue="17", serves="writing", labels=frozenset(LETTERS))]


#: ``isac bench all`` (entry point ``isac_arch.benchmark_specs``)
BENCHMARKS = _specs()
