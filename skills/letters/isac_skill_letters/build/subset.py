"""The shipped letters: a few of each of the 52, from writers held out of all training (``sha1(writer) % 5 == 0``).

``python -m isac_skill_letters.build.subset --data ../shared/data`` rebuilds
``isac_skill_letters/data/letters-subset.jsonl.gz`` from UNIPEN's 1b (capitals) and 1c (small letters) in the
shared format (the writing skill's :mod:`~isac_handwriting.strokes` reads and writes it).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence

import numpy as np

from isac_skill_letters.alphabet import LETTERS
from isac_skill_letters.teacher import DEFAULT_LETTERS

__all__ = ["LETTER_FILES", "build_subset", "letter_files", "main"]

#: the shared files of letters: capitals, small letters
LETTER_FILES = ("unipen-1b-dev.jsonl.gz", "unipen-1c-dev.jsonl.gz")


def letter_files(data: str | Path | None = None) -> list[Path]:
    """The shared letter files in ``data`` (a folder), else where the writing skill finds the shared data."""
    from isac_handwriting.strokes import shared_data_file

    if data is not None:
        paths = [Path(data) / name for name in LETTER_FILES]
    else:
        paths = [p for p in (shared_data_file(name) for name in LETTER_FILES) if p is not None]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing or not paths:
        raise FileNotFoundError(f"the shared letter files are not there ({', '.join(missing) or LETTER_FILES}): "
                                "give --data FOLDER or set $ISAC_UNIPEN")
    return paths


def build_subset(paths: Sequence[str | Path], out: str | Path = DEFAULT_LETTERS, *, per_label: int = 4,
                 seed: int = 0) -> list[dict]:
    """``per_label`` letters of each of the 52 from held-out writers, quality ``OK`` first, one per writer and
    letter where there are enough writers; written to ``out``, returned."""
    from isac_handwriting.strokes import is_held_out, iter_records, write_jsonl

    rng = np.random.default_rng(seed)
    pools: dict[str, list[dict]] = {ch: [] for ch in LETTERS}
    for p in paths:
        for rec in iter_records(p):
            if rec.get("label") in pools and rec.get("strokes") and is_held_out(rec["writer"]):
                pools[rec["label"]].append(rec)
    chosen = []
    for ch in LETTERS:
        order = [pools[ch][i] for i in rng.permutation(len(pools[ch]))]
        order.sort(key=lambda r: r.get("quality") != "OK")  # stable: OK ones first, in random order
        seen: set[str] = set()
        pick = [r for r in order if not (r["writer"] in seen or seen.add(r["writer"]))][:per_label]
        chosen.extend(pick)
    write_jsonl(chosen, out)
    return chosen


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m isac_skill_letters.build.subset")
    ap.add_argument("--data", type=Path, default=None, help="folder of the shared files (default: found)")
    ap.add_argument("--out", type=Path, default=DEFAULT_LETTERS)
    ap.add_argument("--per-label", type=int, default=4)
    args = ap.parse_args(argv)
    chosen = build_subset(letter_files(args.data), args.out, per_label=args.per_label)
    print(f"wrote {len(chosen)} letters of {len({r['writer'] for r in chosen})} held-out writers to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
