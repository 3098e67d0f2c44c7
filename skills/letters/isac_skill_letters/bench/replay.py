"""Reading with memory replayed offline from kept sessions: how the memory's settings read the same demonstrations.

``python -m isac_skill_letters.bench.replay --ltm DIR [--ltm DIR ...]`` reads the session LTM files that
``isac bench sessions --data FILE --keep DIR`` kept (one per writer), and replays each session with every
setting of a grid (space, bandwidth ``h``, weight ``w``, pseudo-count ``alpha``): at each demonstration, the
letter reader's reading of its knowledge model (recomputed from the stored arrays, as the skill reads them),
the case of the letters learned before it, and every earlier model of the person with the label it ended with
(each wrong label or question was corrected to the taught letter, as the bench corrects it) — what the skill's
memory view holds at that point. The writers are split in two by a hash of their name (``--half``), so that
settings chosen on one half are reported on the other. Prints JSON (and a table), one row per setting.

It replays what :meth:`LettersSkill.learn` does with the bench's memory, not a model of it: the same
:class:`~isac_handwriting.reading.MemoryReader` combination, ``label_of``, and disagreement test.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["load_sessions", "main", "replay"]


def load_sessions(dirs: Sequence[Path]) -> list[dict[str, Any]]:
    """Each kept session: writer, taught labels, and per demonstration its features (in the order taught)."""
    from isac_arch.memory.ltm import LtmStore
    from isac_handwriting.reading import ink_strokes, reader_features
    from isac_handwriting.skill import embed_full

    out = []
    for d in dirs:
        for path in sorted(Path(d).glob("session-*.sqlite")):
            with LtmStore(path, readonly=True) as store:
                eps = sorted(store.list(memory="episodic"), key=lambda e: e.created)
                models = {m.parent: m for m in store.list(memory="procedural", kind="behaviour_model")}
                X, y, writer = [], [], None
                for e in eps:
                    m = models.get(e.id)
                    if m is None:
                        continue
                    a = store.get(m.id, skip_prefix="png_").arrays
                    c = np.asarray(a["contact"], bool)
                    X.append(reader_features(ink_strokes(embed_full(np.asarray(a["km.embedding01_"], float), c), c)))
                    y.append(str(e.meta["teacher_label"]))
                    writer = e.meta.get("person")
            if X:
                out.append({"writer": writer, "X": np.array(X), "y": y})
    return out


def half_of(writer: str) -> int:
    return int(hashlib.sha1(writer.encode()).hexdigest()[:8], 16) % 2


def replay(sessions: list[dict[str, Any]], *, space: str, bandwidth: float, weight: float, alpha: float,
           threshold: float | None = None, case_prior: float | None = None, skill: Any = None) -> dict[str, Any]:
    """The sessions read with these settings (``bandwidth`` 0: no memory; ``threshold``, ``case_prior``: the
    skill's, None: as configured): right, wrong and questions, pooled."""
    from isac_handwriting.reading import MemoryReader

    from isac_skill_letters.alphabet import TWINS
    from isac_skill_letters.skill import LettersSkill

    skill = skill or LettersSkill()
    skill.threshold = threshold
    if case_prior is not None:
        skill.config["case_prior"] = case_prior
    else:
        skill.config.pop("case_prior", None)
    reader = skill.reader
    classes = [str(c) for c in reader.classes_]
    mr = MemoryReader(classes, bandwidth=bandwidth or 1.0, weight=weight, alpha=alpha)
    right = wrong = asked = right_case = n_first = right_first = asked_first = 0
    for s in sessions:
        # the readings and places of the session's demonstrations, once per reader and space
        key = (id(reader), space)
        if s.get("_read", (None,))[0] != key:
            s["_read"] = (key, reader.predict_proba(s["X"]), np.stack([reader.embed(x, space=space) for x in s["X"]]))
        P, E = s["_read"][1], s["_read"][2]
        skill._recent_case = {}
        seen: set[str] = set()
        for i, truth in enumerate(s["y"]):
            reading = skill._reading(P[i])
            share = None
            # with a memory view the context is the person's letters as they stand (all corrected to the truth)
            skill._memory_cases = (["upper" if t.isupper() else "lower" for t in s["y"][:i] if t not in TWINS]
                                   if bandwidth else None)
            if bandwidth and i:
                d = np.sqrt(np.maximum(2.0 - 2.0 * E[:i] @ E[i], 0.0))
                k = np.exp(-(d / bandwidth) ** 2)
                vote = np.bincount([classes.index(t) for t in s["y"][:i]], weights=k, minlength=len(classes))
                combined = skill._reading(mr.combine(P[i], vote))
                share = skill.memory_disagreement(reading, combined, vote, set(s["y"][:i]))
                reading = combined
            label, conf, settled, _ = skill.label_of(reading)
            skill._memory_cases = None
            if share is not None:
                label, settled = None, False
            if label is not None and settled:
                skill._recent_case[str(i)] = "upper" if label.isupper() else "lower"
            first = truth not in seen
            seen.add(truth)
            n_first += first
            if label is None:
                asked += 1
                asked_first += first
            elif label == truth:
                right += 1
                right_first += first
            else:
                wrong += 1
            right_case += label is not None and label.lower() == truth.lower()
    given = right + wrong
    return {"space": space, "h": bandwidth, "w": weight, "alpha": alpha, "threshold": skill._threshold(),
            "case_prior": float(skill.config.get("case_prior", 0.97)), "n": given + asked, "right": right,
            "wrong": wrong, "asked": asked, "accuracy": right / given if given else None,
            "either_case": right_case / given if given else None,
            "first": right_first / (n_first - asked_first) if n_first > asked_first else None}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m isac_skill_letters.bench.replay")
    ap.add_argument("--ltm", type=Path, action="append", required=True, help="a folder of kept session files")
    ap.add_argument("--half", type=int, choices=(0, 1), default=None, help="only the writers of this half")
    ap.add_argument("--space", action="append", default=None)
    ap.add_argument("--h", type=float, action="append", default=None)
    ap.add_argument("--w", type=float, action="append", default=None)
    ap.add_argument("--alpha", type=float, action="append", default=None)
    ap.add_argument("--threshold", type=float, action="append", default=None)
    ap.add_argument("--case-prior", type=float, action="append", default=None)
    ap.add_argument("--reader", type=Path, default=None, help="a letter reader file (default: the shipped one)")
    ap.add_argument("--no-new-letter-asks", action="store_true",
                    help="memory_new_letter_asks off: the memory may move a reading to a letter the person never taught")
    args = ap.parse_args(argv)
    if args.reader is not None and not args.reader.is_file():
        ap.error(f"--reader {args.reader}: no such file")
    sessions = load_sessions(args.ltm)
    if args.half is not None:
        sessions = [s for s in sessions if half_of(s["writer"]) == args.half]
    if not sessions:
        ap.error("no kept session files there")
    from isac_skill_letters.skill import LettersSkill

    skill = LettersSkill({"reader": str(args.reader)} if args.reader else {})
    skill.memory_new_letter_asks = not args.no_new_letter_asks
    out = [replay(sessions, space="hidden", bandwidth=0.0, weight=1.0, alpha=0.05, skill=skill)]
    for sp, h, w, a, t, c in itertools.product(args.space or ["hidden"], args.h or [0.45], args.w or [1.0],
                                               args.alpha or [0.05], args.threshold or [None],
                                               args.case_prior or [None]):
        out.append(replay(sessions, space=sp, bandwidth=h, weight=w, alpha=a, threshold=t, case_prior=c,
                          skill=skill))
    print(json.dumps({"writers": len(sessions), "n": sum(len(s["y"]) for s in sessions), "settings": out}))
    for r in out:
        print(f"{r['space']:>8} h {r['h']:<5} w {r['w']:<4} a {r['alpha']:<5} t {r['threshold']:.3f} "
              f"prior {r['case_prior']:<6} acc {r['accuracy']:.4f} of all {r['right'] / r['n']:.4f} either "
              f"{r['either_case']:.4f} first {r['first']:.4f} wrong {r['wrong']} asked {r['asked']}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
