"""Where the tests find real digits.

Two sources, and which test takes which:

- :data:`FIXTURE`, shipped in ``tests/data`` (licence note beside it): 50 real digits, one of each label
  0-9 from each of five held-out writers of five labs (tablets at 60-200 Hz). Every numeric test of the
  models, the recognisers, the teaching and the writing runs on it, so nothing skips on a clone.
- :data:`LARGE`, the shared UNIPEN sample (``$ISAC_UNIPEN``, or ``../shared/data`` beside the
  repository; :func:`isac_handwriting.strokes.shared_data_file`), when present. Only the statistical tests take it,
  through :data:`STATISTICS`: they then run over hundreds of held-out digits instead of the fixture's 50,
  against the same bounds.

Rebuild the fixture (from the repository root, with the shared file beside it)::

    python tests/digit_data.py
"""

from __future__ import annotations

import itertools
import random
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

from isac_handwriting.strokes import is_held_out, iter_records, shared_data_file, write_jsonl

__all__ = ["FIXTURE", "LARGE", "STATISTICS", "held_out_records"]

FIXTURE: Path = Path(__file__).with_name("data") / "unipen-digits-fixture.jsonl.gz"
LARGE: Path | None = shared_data_file()
STATISTICS: Path = LARGE or FIXTURE

#: the fixture's writers: five labs, five tablets, held out by the project's split
FIXTURE_WRITERS = ("syn/tds-dig21", "uqb/py_3828", "ibm/r04-04", "apb/Kenny_Wee", "ced/KKFG6658")


def held_out_records(n: int, *, step: int = 1, path: Path = STATISTICS,
                     min_rate_hz: float = 50.0) -> list[dict[str, Any]]:
    """Up to ``n`` held-out digits (raw records) from ``path``, every ``step``-th on the large sample.

    The fixture is small and already a spread of writers and labels, so on it every digit is taken
    (``step`` is for thinning the large sample's runs of one writer).
    """
    recs = (r for r in iter_records(path) if is_held_out(r["writer"]) and float(r["rate_hz"]) >= min_rate_hz)
    if path != FIXTURE:
        recs = itertools.islice(recs, 0, None, step)
    return list(itertools.islice(recs, n))


def _build(data: Path, out: Path = FIXTURE, *, seed: int = 0) -> list[dict[str, Any]]:
    """One digit of each label from each fixture writer: quality ``OK`` preferred, then a seeded pick."""
    by: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in iter_records(data):
        if r["writer"] in FIXTURE_WRITERS and r["strokes"]:
            by[r["writer"], r["label"]].append(r)
    rng = random.Random(seed)
    chosen = []
    for w in FIXTURE_WRITERS:
        for label in "0123456789":
            pool = sorted(by[w, label], key=lambda r: r["id"])
            ok = [r for r in pool if r.get("quality") == "OK"] or pool
            if not ok:
                raise SystemExit(f"writer {w!r} has no digit {label!r} in {data}")
            chosen.append(rng.choice(ok))
    write_jsonl(chosen, out)
    return chosen


if __name__ == "__main__":
    src = Path(sys.argv[1]) if len(sys.argv) > 1 else shared_data_file()
    if src is None:
        raise SystemExit("the shared UNIPEN file is not here: pass its path, or set $ISAC_UNIPEN")
    recs = _build(src)
    print(f"wrote {len(recs)} digits of {len({r['writer'] for r in recs})} writers to {FIXTURE}")
