"""Handwritten characters (digits, letters) in the shared JSONL format, the one reader of it, the one stratified
sampler, and the teacher's pen path made from a character.

File format (``.jsonl`` or ``.jsonl.gz``, one JSON object a line): ``id``, ``source``,
``writer``, ``label``, ``quality``, ``rate_hz``, ``mm_per_unit``, ``strokes`` (list of
pen-down strokes, each a list of ``[x, y]`` in tablet units).

The y axis: the shared README says "y up", but the UNIPEN file's digits come out upside
down when drawn with y up (checked on every contributing lab: 2s, 3s, 4s, 7s are mirrored
top-to-bottom, not rotated), i.e. its y points DOWN, as on a tablet screen. So a record may
carry an optional field ``"y_up": true|false``; without it :data:`DEFAULT_Y_UP` (False,
the UNIPEN convention as measured) applies. Records written by this package
(:func:`isac_handwriting.ink.to_jsonl_record`) are in page mm with y up and say ``"y_up": true``.
:meth:`Character.strokes_mm` and :func:`teacher_path` always give y up (upright characters).

The shipped subset ``data/digits-subset.jsonl.gz`` of this package (10 digits of each label, held-out writers
only) is rebuilt by ``python -m isac_skill_writing.build.subset build-subset --data PATH --out PATH``.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import random
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DEFAULT_SUBSET",
    "DEFAULT_Y_UP",
    "Character",
    "TeacherPath",
    "character_from_record",
    "is_held_out",
    "iter_records",
    "load_characters",
    "runs",
    "shared_data_file",
    "stratified",
    "teacher_path",
    "write_jsonl",
]

#: The shipped subset: 100 digits (10 per label) from held-out writers.
DEFAULT_SUBSET: Path = Path(__file__).with_name("data") / "digits-subset.jsonl.gz"

#: y direction of records without a "y_up" field (the UNIPEN file: y down, measured).
DEFAULT_Y_UP: bool = False

_ERR_FIELD = "{path}:{line}: record lacks field {field!r}; expected the shared digit format (id, writer, label, rate_hz, mm_per_unit, strokes)."
_ERR_EMPTY = "digit {id!r} has no pen-down points; expected at least one stroke with one [x, y] point."
_ERR_SIZE = "size_mm must be positive, got {got!r}."
_ERR_RATE = "digit {id!r}: rate_hz must be positive, got {got!r}."


def shared_data_file(name: str = "unipen-1a-dev.jsonl.gz") -> Path | None:
    """The large UNIPEN sample, when it is there; ``None`` on a clone without it.

    Looked for, in order: ``$ISAC_UNIPEN`` (the folder of the shared files, or one file), then
    ``shared/data/<name>`` beside the repository (``../shared/data`` from its root). Never an absolute
    path of one machine: a clone with nothing beside it gets ``None`` and uses the shipped digits.
    """
    candidates = []
    env = os.environ.get("ISAC_UNIPEN", "")
    if env:
        p = Path(env).expanduser()
        candidates.append(p / name if p.is_dir() else p)
    candidates.append(Path(__file__).resolve().parents[3].parent / "shared" / "data" / name)
    return next((p for p in candidates if p.is_file()), None)


def runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Starts and (exclusive) ends of the runs of True in a boolean array: ``[(a, b), ...]``."""
    e = np.diff(np.r_[0, np.asarray(mask).astype(np.int8), 0])
    return list(zip(np.flatnonzero(e == 1).tolist(), np.flatnonzero(e == -1).tolist()))


def is_held_out(writer: str) -> bool:
    """Project-wide writer split: a writer is held out iff sha1(writer) % 5 == 0."""
    return int(hashlib.sha1(writer.encode()).hexdigest(), 16) % 5 == 0


@dataclass(frozen=True)
class Character:
    """One handwritten digit.

    Attributes
    ----------
    id, writer, label : str
    rate_hz : float
        Samples per second: consecutive points are 1/rate_hz s apart.
    mm_per_unit : float
        Millimetres per coordinate unit.
    strokes : list of ndarray of shape (n_i, 2)
        Pen-down strokes in coordinate units, as stored (see ``y_up``).
    source, quality : str
    y_up : bool
        Whether the stored y points up (False for the UNIPEN file).
    """

    id: str
    writer: str
    label: str
    rate_hz: float
    mm_per_unit: float
    strokes: list[NDArray[np.float64]] = field(repr=False)
    source: str = ""
    quality: str = ""
    y_up: bool = DEFAULT_Y_UP

    def strokes_mm(self) -> list[NDArray[np.float64]]:
        """Strokes in millimetres, y UP (upright digit), each of shape (n_i, 2)."""
        sign = np.array([1.0, 1.0 if self.y_up else -1.0])
        return [s * self.mm_per_unit * sign for s in self.strokes]

    def to_record(self) -> dict:
        """The digit as a JSON-able record of the shared format."""
        return {
            "id": self.id,
            "source": self.source,
            "writer": self.writer,
            "label": self.label,
            "quality": self.quality,
            "rate_hz": self.rate_hz,
            "mm_per_unit": self.mm_per_unit,
            "strokes": [np.asarray(s, dtype=float).tolist() for s in self.strokes],
            "y_up": self.y_up,
        }


def _open_text(path: Path):
    return gzip.open(path, "rt", encoding="utf-8") if path.suffix == ".gz" else open(path, encoding="utf-8")


def stratified(digits: list[Any], limit: int, seed: int, *, by_writer: bool = False) -> list[Any]:
    """``limit`` digits, as even across labels as the file allows, seeded.

    With ``by_writer`` also as even across writers as the labels allow: each label's next digit is one of the
    writer with the fewest digits drawn so far (a writer with hundreds of digits would otherwise give a
    share of the sample as large as their share of the file: on the development file's held-out writers one
    gives 268 of 1,000 by label alone, 55 of 1,000 by label and writer; the issue's file of unseen writers has
    63 writers for 1,000 digits). Without it the draw is the one the benchmark has always made.
    """
    by: dict[str, list[Any]] = defaultdict(list)
    for d in digits:
        by[d.label].append(d)
    rng = random.Random(seed)
    for v in by.values():
        rng.shuffle(v)
    out: list[Any] = []
    taken: dict[str, int] = defaultdict(int)
    labels = sorted(by)
    i = 0
    while len(out) < limit and any(by.values()):
        lab = labels[i % len(labels)]
        pool = by[lab]
        if pool:
            # the last of the shuffled pool among the least-drawn writers' (the same pop as without by_writer)
            k = (max(range(len(pool)), key=lambda j: (-taken[pool[j].writer], j)) if by_writer
                 else len(pool) - 1)
            d = pool.pop(k)
            taken[d.writer] += 1
            out.append(d)
        i += 1
    return out


def write_jsonl(records: Iterable[dict], path: str | Path) -> Path:
    """Write records one a line (gzip when ``path`` ends in ``.gz``)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    opener = gzip.open(p, "wt", encoding="utf-8") if p.suffix == ".gz" else open(p, "w", encoding="utf-8")
    with opener as fh:
        for rec in records:
            fh.write(json.dumps(rec, separators=(",", ":")) + "\n")
    return p


def iter_records(path: str | Path) -> Iterator[dict]:
    """Yield the raw JSON records of a ``.jsonl`` / ``.jsonl.gz`` file."""
    p = Path(path)
    with _open_text(p) as fh:
        for line in fh:
            line = line.strip()
            if line:
                yield json.loads(line)


def character_from_record(rec: dict, where: str = "record") -> Character:
    """A :class:`Character` from one record of the shared format; ``where`` (``path:line``) names it in errors."""
    if not isinstance(rec, dict):
        raise ValueError(f"{where}: a digit record is a JSON object, got {type(rec).__name__}")
    for key in ("id", "writer", "label", "rate_hz", "mm_per_unit", "strokes"):
        if key not in rec:
            path, _, line = where.rpartition(":")
            raise ValueError(_ERR_FIELD.format(path=path or where, line=line if path else "?", field=key))
    strokes = [np.asarray(s, dtype=float).reshape(-1, 2) for s in rec["strokes"] if len(s) > 0]
    return Character(
        id=str(rec["id"]),
        writer=str(rec["writer"]),
        label=str(rec["label"]),
        rate_hz=float(rec["rate_hz"]),
        mm_per_unit=float(rec["mm_per_unit"]),
        strokes=strokes,
        source=str(rec.get("source", "")),
        quality=str(rec.get("quality", "")),
        y_up=bool(rec.get("y_up", DEFAULT_Y_UP)),
    )


def load_characters(path: str | Path | None = None, *, held_out: bool | None = None) -> list[Character]:
    """Load every character of a file in the shared format.

    Parameters
    ----------
    path : str or Path, optional
        ``.jsonl`` or ``.jsonl.gz``; default the shipped held-out subset
        :data:`DEFAULT_SUBSET`.
    held_out : bool, optional
        Only the held-out writers' (True, :func:`is_held_out`) or only the others' (False); all by default.

    Returns
    -------
    list of Character
    """
    p = Path(path) if path is not None else DEFAULT_SUBSET
    return [character_from_record(rec, f"{p}:{i + 1}") for i, rec in enumerate(iter_records(p))
            if held_out is None or is_held_out(str(rec.get("writer", ""))) == held_out]


# --------------------------------------------------------------------------- teacher path
@dataclass(frozen=True)
class TeacherPath:
    """The teacher's intended pen path on the page.

    Attributes
    ----------
    t : ndarray of shape (M,)
        Time, s, from 0, strictly increasing.
    xyz_page_mm : ndarray of shape (M, 3)
        Pen tip in the page frame, mm (z = height above the paper; 0 while writing).
    pen_down : ndarray of shape (M,), bool
        True on the writer's recorded pen-down samples.
    stroke_id : ndarray of shape (M,), int
        Index of the stroke a pen-down sample belongs to, -1 in the air.
    digit_id, label : str
    """

    t: NDArray[np.float64]
    xyz_page_mm: NDArray[np.float64]
    pen_down: NDArray[np.bool_]
    stroke_id: NDArray[np.int64]
    digit_id: str = ""
    label: str = ""

    @property
    def duration(self) -> float:
        """Length of the path, s."""
        return float(self.t[-1] - self.t[0])

    def strokes_mm(self) -> list[NDArray[np.float64]]:
        """The pen-down strokes on the page, each of shape (n_i, 2), mm."""
        return [self.xyz_page_mm[self.stroke_id == k, :2] for k in range(int(self.stroke_id.max()) + 1)]


def _hermite(p0, p1, v0, v1, T, s):
    """Cubic Hermite from p0 (velocity v0) to p1 (velocity v1) over T, at fractions s (n,)."""
    s = s[:, None]
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    return h00 * p0 + h10 * T * v0 + h01 * p1 + h11 * T * v1


def _end_velocity(stroke: NDArray[np.float64], dt: float, at_end: bool, cap: float) -> NDArray[np.float64]:
    if len(stroke) < 2:
        return np.zeros(2)
    v = (stroke[-1] - stroke[-2]) / dt if at_end else (stroke[1] - stroke[0]) / dt
    n = float(np.linalg.norm(v))
    return v if n <= cap else v * (cap / n)


def teacher_path(
    digit: Character,
    size_mm: float = 40.0,
    at: tuple[float, float] = (105.0, 150.0),
    lift_mm: float = 10.0,
    *,
    air_speed_mm_s: float = 150.0,
    min_air_s: float = 0.25,
    approach_s: float = 0.4,
    hold_s: float = 0.1,
    dt_s: float = 0.005,
    time_scale: float = 1.0,
) -> TeacherPath:
    """Turn a digit into the teacher's pen path on the page.

    The digit is scaled so its bounding-box height is ``size_mm`` (aspect kept; a very wide,
    flat digit is capped at 1.5 ``size_mm`` wide) and centred on ``at``. Pen-down samples
    keep the writer's own timing (1/rate_hz apart) and are resampled every ``dt_s`` by
    monotone cubic (PCHIP) interpolation, so the drag is smooth even for 10 Hz tablets.
    Pen-up moves, which the data does not record, are synthesised: the pen leaves the paper
    with a quick lift (z = lift * sin(pi s), s the time fraction), moving in x-y along a cubic
    Hermite that matches the end/start velocities of the strokes, duration
    ``max(min_air_s, 0.1 + distance / air_speed_mm_s)``. The path starts ``lift_mm`` above
    the first point (``hold_s`` still, then an ``approach_s`` descent) and ends with the
    mirror-image retreat.

    Parameters
    ----------
    digit : Character
    size_mm : float
        Height of the written digit, mm.
    at : (float, float)
        Centre of the digit's bounding box on the page, mm.
    lift_mm : float
        Pen height between strokes and at start/end, mm.
    air_speed_mm_s, min_air_s, approach_s, hold_s : float
        Synthesised pen-up moves (see above).
    dt_s : float
        Output sampling period, s.
    time_scale : float
        Multiplies the writer's timing (1 = the writer's own; e.g. ``size_mm / height of
        the original`` keeps the writer's speed in mm/s instead of their duration).

    Returns
    -------
    TeacherPath
        Sampled every ``dt_s`` seconds.
    """
    from scipy.interpolate import PchipInterpolator

    if not size_mm > 0:
        raise ValueError(_ERR_SIZE.format(got=size_mm))
    if not digit.rate_hz > 0:
        raise ValueError(_ERR_RATE.format(id=digit.id, got=digit.rate_hz))
    strokes = [s for s in digit.strokes_mm() if len(s) > 0]  # mm, y up
    if not strokes:
        raise ValueError(_ERR_EMPTY.format(id=digit.id))
    allp = np.concatenate(strokes)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    h, w = float(hi[1] - lo[1]), float(hi[0] - lo[0])
    scale = size_mm / max(h, w / 1.5, 1e-9)
    centre = (lo + hi) / 2
    page = [(s - centre) * scale + np.asarray(at, dtype=float) for s in strokes]
    if not time_scale > 0:
        raise ValueError(f"time_scale must be positive, got {time_scale!r}.")
    dt_w = time_scale / digit.rate_hz

    ts: list[NDArray] = []
    xyz: list[NDArray] = []
    down: list[NDArray] = []
    sid: list[NDArray] = []
    t_now = 0.0

    def emit(t_rel: NDArray, pts: NDArray, is_down: bool, k: int) -> None:
        nonlocal t_now
        ts.append(t_now + t_rel)
        xyz.append(pts)
        down.append(np.full(len(t_rel), is_down))
        sid.append(np.full(len(t_rel), k if is_down else -1))

    def air(p0: NDArray, p1: NDArray, z0: float, z1: float, T: float, v0: NDArray, v1: NDArray, mode: str) -> None:
        nonlocal t_now
        n = max(int(round(T / dt_s)), 2)
        s = np.arange(1, n) / n  # both ends excluded: they belong to the strokes
        if mode == "between":
            xy = _hermite(p0, p1, v0, v1, T, s)
            z = lift_mm * np.sin(np.pi * s)
        else:  # descend (z0 -> 0) or ascend (0 -> z1), straight down/up, fast at the paper
            xy = np.repeat(p0[None], len(s), axis=0)
            z = z0 * np.cos(0.5 * np.pi * s) if mode == "descend" else z1 * np.sin(0.5 * np.pi * s)
        emit(s * T, np.c_[xy, z], False, -1)
        t_now += T

    # approach: hold lift_mm above the first point, then descend
    first = page[0][0]
    n_hold = max(int(round(hold_s / dt_s)), 1)
    emit(np.arange(n_hold) * dt_s, np.c_[np.repeat(first[None], n_hold, 0), np.full(n_hold, lift_mm)], False, -1)
    t_now += n_hold * dt_s
    air(first, first, lift_mm, 0.0, approach_s, np.zeros(2), np.zeros(2), "descend")
    cap = 3.0 * air_speed_mm_s
    for k, st in enumerate(page):
        dur = (len(st) - 1) * dt_w
        if len(st) >= 2:
            n = max(int(np.floor(dur / dt_s + 1e-9)), 1)
            tr = np.r_[np.arange(n) * dt_s, dur]
            # PCHIP needs strictly increasing time: the writer's samples are (uniform) 1/rate_hz apart
            tt = np.arange(len(st)) * dt_w
            pts = PchipInterpolator(tt, st, axis=0)(tr)
        else:
            tr, pts = np.zeros(1), st.copy()
        emit(tr, np.c_[pts, np.zeros(len(tr))], True, k)
        t_now += float(tr[-1])
        if k + 1 < len(page):
            nxt = page[k + 1]
            dist = float(np.linalg.norm(nxt[0] - st[-1]))
            T = max(min_air_s, 0.1 + dist / air_speed_mm_s)
            air(st[-1], nxt[0], 0.0, 0.0, T, _end_velocity(st, dt_w, True, cap), _end_velocity(nxt, dt_w, False, cap), "between")
    last = page[-1][-1]
    air(last, last, 0.0, lift_mm, approach_s, np.zeros(2), np.zeros(2), "ascend")
    emit(np.arange(n_hold) * dt_s, np.c_[np.repeat(last[None], n_hold, 0), np.full(n_hold, lift_mm)], False, -1)

    t = np.concatenate(ts)
    # ensure strictly increasing (a one-point stroke shares its instant with the next air sample)
    keep = np.r_[True, np.diff(t) > 1e-9]
    return TeacherPath(
        t=t[keep],
        xyz_page_mm=np.concatenate(xyz)[keep],
        pen_down=np.concatenate(down)[keep],
        stroke_id=np.concatenate(sid)[keep].astype(np.int64),
        digit_id=digit.id,
        label=digit.label,
    )
