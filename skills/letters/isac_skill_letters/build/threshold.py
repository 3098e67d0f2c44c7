"""The letter reader's threshold by a stated rule, on its validation writers only (issue 28).

Usage (after ``python -m isac_skill_letters.build.reader ... --cache DIR``, whose cache holds the pen paths'
features)::

    OPENBLAS_NUM_THREADS=1 python -m isac_skill_letters.build.threshold --cache /tmp/letters [--write]

The rule: **the lowest threshold of the grid at which teaching sessions of the reader's validation writers meet
issue 28's letter goals** (:data:`~isac_skill_letters.bench.sessions.GOALS`: capitals >= 97 % right among the labels
given, small letters >= 96 % and >= 97 % in either case). The validation writers are fold 0 of the writers that
are not held out (:func:`~isac_handwriting.build.taught.fold_of`): the reader was never trained on them (the build
fitted its temperature on their knowledge models), and no held-out writer is read. Each of them teaches their own
pen paths of one case in a seeded random order, read with memory as the skill reads a session (the offline replay,
:func:`isac_skill_letters.bench.replay.replay`, with the skill's settings), every wrong label or question corrected.
A question is a correction the person makes, not an error, so a higher threshold buys accuracy among the labels
given with questions: the table prints the questions per 50 letters beside each threshold. No threshold of the
grid meeting the goals: the highest is taken, and said.

``--write`` stores the threshold in the reader file (``meta_threshold_rule`` says how it was chosen).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["choose", "main", "validation_sessions"]

#: the thresholds looked at, lowest first
GRID = tuple(round(t, 2) for t in np.arange(0.35, 0.951, 0.05))


def validation_sessions(cache: Path, *, seed: int = 0) -> dict[str, list[dict[str, Any]]]:
    """Per case, a session per validation writer (fold 0, not held out) of their own pen paths of that case, in a
    seeded random order, in the replay's format (``writer``, ``X``, ``y``)."""
    from isac_handwriting.build.taught import fold_of
    from isac_handwriting.strokes import is_held_out

    f = cache / "pen-features.npz"
    if not f.exists():
        raise FileNotFoundError(f"{f} not found: build the reader with --cache {cache} first")
    with np.load(f, allow_pickle=False) as z:
        X, y, w = z["X"], z["y"].astype(str), z["writer"].astype(str)
    val = np.array([not is_held_out(a) and fold_of(a) == 0 for a in w])
    rng = np.random.default_rng(seed)
    out: dict[str, list[dict[str, Any]]] = {"upper": [], "lower": []}
    for case in out:
        for writer in sorted(set(w[val].tolist())):
            idx = np.flatnonzero(val & (w == writer) & (np.char.isupper(y) == (case == "upper")))
            if len(idx):
                idx = rng.permutation(idx)
                out[case].append({"writer": writer, "X": X[idx].astype(float), "y": y[idx].tolist()})
    return out


def choose(sessions: dict[str, list[dict[str, Any]]], skill: Any, grid: Sequence[float] = GRID) -> dict[str, Any]:
    """Each threshold of ``grid`` replayed on ``sessions`` with the skill's memory settings, and the lowest that
    meets every goal."""
    from isac_skill_letters.bench.replay import replay
    from isac_skill_letters.bench.sessions import GOALS
    from isac_skill_letters.skill import MEMORY_BANDWIDTH

    space = skill.memory_space
    h = float(skill.memory_bandwidth if skill.memory_bandwidth is not None else MEMORY_BANDWIDTH[space])
    rows = []
    for t in grid:
        row: dict[str, Any] = {"threshold": float(t)}
        for case, ss in sessions.items():
            r = replay(ss, space=space, bandwidth=h, weight=skill.memory_weight, alpha=skill.memory_alpha,
                       threshold=float(t), skill=skill)
            row[f"{case}_accuracy"] = r["accuracy"]
            row[f"{case}_accuracy_either_case"] = r["either_case"]
            row[f"{case}_questions_per_50"] = 50.0 * r["asked"] / r["n"]
            row[f"{case}_n"] = r["n"]
        row["meets"] = all(row[k] is not None and row[k] >= v for case in sessions for k, (_, v) in GOALS[case].items())
        rows.append(row)
    met = [r for r in rows if r["meets"]]
    chosen = (met or rows)[0 if met else -1]
    return {"rows": rows, "threshold": chosen["threshold"], "met": bool(met),
            "writers": {case: len(ss) for case, ss in sessions.items()}}


def main(argv: Sequence[str] | None = None) -> int:
    from isac_skill_letters.reader import DEFAULT_LETTER_READER, LetterReader
    from isac_skill_letters.skill import LettersSkill

    ap = argparse.ArgumentParser(prog="python -m isac_skill_letters.build.threshold")
    ap.add_argument("--cache", type=Path, required=True, help="the reader build's cache folder (pen-features.npz)")
    ap.add_argument("--reader", type=Path, default=DEFAULT_LETTER_READER)
    ap.add_argument("--seed", type=int, default=0, help="seed of the sessions' orders")
    ap.add_argument("--write", action="store_true", help="store the chosen threshold in the reader file")
    args = ap.parse_args(argv)
    if not args.reader.is_file():
        ap.error(f"--reader {args.reader}: no such file")
    try:
        sessions = validation_sessions(args.cache, seed=args.seed)
    except FileNotFoundError as exc:
        ap.error(str(exc))
    skill = LettersSkill({"reader": str(args.reader)})
    out = choose(sessions, skill)
    print(json.dumps(out))
    print(f"{'threshold':>9} {'capitals':>9} {'q/50':>5} {'small':>7} {'either':>7} {'q/50':>5}  goals")
    for r in out["rows"]:
        print(f"{r['threshold']:>9.2f} {r['upper_accuracy']:>9.4f} {r['upper_questions_per_50']:>5.2f} "
              f"{r['lower_accuracy']:>7.4f} {r['lower_accuracy_either_case']:>7.4f} {r['lower_questions_per_50']:>5.2f}"
              f"  {'met' if r['meets'] else '-'}")
    print(f"chosen: {out['threshold']:.2f} ({'the lowest meeting the goals' if out['met'] else 'NO threshold met the goals: the highest'};"
          f" {out['writers']['upper']} + {out['writers']['lower']} validation writers' sessions)")
    if args.write:
        reader = LetterReader.load(args.reader)
        reader.threshold = float(out["threshold"])
        meta = {**reader.meta_, "threshold_rule": np.array(json.dumps(
            {"rule": "lowest threshold meeting issue 28's goals in validation writers' sessions",
             "met": out["met"], "rows": out["rows"]}))}
        reader.save(args.reader, **meta)
        print(f"wrote the threshold {reader.threshold:.2f} into {args.reader}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
