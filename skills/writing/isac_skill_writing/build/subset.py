"""The shipped digits (``isac_handwriting/data/digits-subset.jsonl.gz``): 10 of each label, held-out writers only.

``python -m isac_skill_writing.build.subset build-subset --data PATH --out PATH`` rebuilds it.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence

import numpy as np

from isac_handwriting.strokes import Character, character_from_record, is_held_out, iter_records, write_jsonl

__all__ = ["build_subset", "main"]


def build_subset(data: str | Path, out: str | Path, *, per_label: int = 10, seed: int = 0) -> list[Character]:
    """Draw ``per_label`` digits of each label 0-9 from HELD-OUT writers only, seeded.

    Quality ``OK`` digits are preferred, at most 2 per writer and label (so more writers
    appear); ``?`` digits of other writers fill the rest.
    Writes ``out`` (gzip if it ends in ``.gz``) and returns the chosen digits.
    """
    rng = np.random.default_rng(seed)
    by_label: dict[str, tuple[list[dict], list[dict]]] = {str(k): ([], []) for k in range(10)}
    for rec in iter_records(data):
        if not is_held_out(rec["writer"]) or rec["label"] not in by_label or not rec["strokes"]:
            continue
        by_label[rec["label"]][0 if rec.get("quality") == "OK" else 1].append(rec)
    chosen: list[dict] = []
    for label in sorted(by_label):
        # OK quality first, but at most `cap` digits per writer and label so several
        # writers are represented; '?' digits of other writers fill what remains
        cap = 2
        taken: dict[str, int] = {}
        pick: list[dict] = []
        for pool in by_label[label]:
            for i in rng.permutation(len(pool)):
                rec = pool[i]
                if len(pick) >= per_label:
                    break
                if taken.get(rec["writer"], 0) < cap:
                    taken[rec["writer"]] = taken.get(rec["writer"], 0) + 1
                    pick.append(rec)
        chosen.extend(sorted(pick, key=lambda r: r["id"]))
    out_p = write_jsonl(chosen, out)
    return [character_from_record(r, f"{out_p}:{i + 1}") for i, r in enumerate(chosen)]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m isac_skill_writing.build.subset build-subset --data PATH --out PATH [--per-label 10] [--seed 0]``."""
    ap = argparse.ArgumentParser(prog="python -m isac_skill_writing.build.subset")
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build-subset", help="draw 10 digits per label from held-out writers")
    b.add_argument("--data", required=True, type=Path)
    b.add_argument("--out", required=True, type=Path)
    b.add_argument("--per-label", type=int, default=10)
    b.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.cmd == "build-subset":
        digits = build_subset(args.data, args.out, per_label=args.per_label, seed=args.seed)
        writers = {d.writer for d in digits}
        print(f"wrote {len(digits)} digits from {len(writers)} held-out writers to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
