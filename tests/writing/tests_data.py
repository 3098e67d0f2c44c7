"""Where the tests find real digits of held-out writers.

The shared UNIPEN file beside the repository (``../shared/data``, or ``$ISAC_UNIPEN``) when it is there, as
in this project's CI; otherwise the held-out subset the project ships (``sim/data``), so the tests still run
on real digits on a user's clone instead of skipping.
"""

import os
from pathlib import Path

from isac_sim.digits import DEFAULT_SUBSET

_ROOT = Path(__file__).resolve().parents[2]
_CANDIDATES = [Path(p) for p in [os.environ.get("ISAC_UNIPEN", "")] if p] + [
    _ROOT.parent / "shared" / "data" / "unipen-1a-dev.jsonl.gz",
    Path("/work/shared/data/unipen-1a-dev.jsonl.gz"),
]
HELD_OUT_DATA = next((p for p in _CANDIDATES if p.exists()), DEFAULT_SUBSET)
