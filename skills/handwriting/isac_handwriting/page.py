"""The page: its observer, which keeps the ink, and its writing lines.

:class:`PageObserver` (``isac_arch.observers: page``) watches the pen every control step and keeps the ink
on the page, each stroke stamped with the simulation time it began; it is read through the actuator
(``actuator.query observe {"observer": "page", "op": ...}``: ``read``, ``clear``, ``new_sheet``, ``save``,
``png``, ``export``, ``sheet``) and attached to the rehearsal's private physics. A demonstration's ink goes on a
teaching sheet, not the page (``sheet``; ``save``/``png``/``export`` with ``{"sheet": "teaching"}``).
The library registers the observer itself (``isac_arch.observers: page``), for the digits and the letters alike.

The writing lines (:func:`writing_lines_mm`) fill the sheet from its top to its bottom, margins aside: both arms
reach all of it with the pen on the paper (measured: a taught digit of each label planned and rehearsed at the
sheet's corners and every 30-60 mm between, on the ISAC arm and on arm7, tracked within 0.25 mm RMS, no joint
nearer its limit than 0.2 rad). When a command does not fit on what is left, the skill plans it on a fresh sheet
(:func:`fresh_sheet`) and asks for one before the arm moves (:func:`new_sheet_action`: the full sheet is saved as
a PNG in the group's data directory, then cleared).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from isac_arch.skills import Observer, ObserverAction, ObserverContext

from .ink import InkRecorder, render_page_png, to_jsonl_record

__all__ = ["LINE_MM", "MARGINS_MM", "PageObserver", "fresh_sheet", "new_sheet_action", "page_summary",
           "used_region_mm", "writing_lines_mm"]

#: the least height of a writing line, mm: a 40 mm digit (the teacher's size) with 7 mm above and below it
LINE_MM = 54.0
#: the sheet's margins, mm: left, bottom, right, top (a writing line's ink may run past its right end by the
#: skill's ``overrun_mm``, up to 10 mm from the sheet's edge)
MARGINS_MM: tuple[float, float, float, float] = (15.0, 10.0, 15.0, 10.0)


def writing_lines_mm(surface: Any, *, line_mm: float = LINE_MM,
                     margins_mm: tuple[float, float, float, float] = MARGINS_MM
                     ) -> tuple[tuple[float, float, float, float], ...]:
    """The lines of the sheet, top to bottom (page mm: x_min, y_min, x_max, y_max; y up the page): its height,
    margins aside, cut into as many lines at least ``line_mm`` tall as it holds, all as tall (an A4 sheet: five
    lines 55.4 mm tall, 180 mm long). The body is to reach the whole sheet with its tool on it (the ISAC arm and
    arm7 do), and the rehearsal judges every plan anyway."""
    W, H = (float(v) for v in surface.size_mm)
    left, bottom, right, top = (float(v) for v in margins_mm)
    if not line_mm > 0 or W - left - right <= 0 or H - bottom - top < line_mm:
        raise ValueError(f"a {W:g} x {H:g} mm sheet with margins {tuple(margins_mm)} mm holds no line "
                         f"{line_mm:g} mm tall")
    n = int((H - bottom - top) // line_mm)
    h = (H - bottom - top) / n
    y_top = H - top
    return tuple((left, y_top - (k + 1) * h, W - right, y_top - k * h) for k in range(n))


def fresh_sheet(page: dict[str, Any]) -> dict[str, Any]:
    """The page observer's status ``page`` as it will be on a new sheet: the same lines, no ink on them."""
    lines = page.get("lines_mm") or [page["band_mm"]]
    return {**page, "n_strokes": 0, "ink_x_max_mm": None, "lines_ink_x_max_mm": [None] * len(lines),
            "sheet": int(page.get("sheet", 1)) + 1}


def new_sheet_action(page: dict[str, Any]) -> tuple[ObserverAction, str]:
    """What a skill puts in ``Plan.before`` to write on a new sheet (the full one, of the status ``page``, saved in
    the group's data directory, then cleared), and the sentence its answer carries (``Plan.note``)."""
    name = f"pages/sheet-{int(page.get('sheet', 1)):04d}-{time.strftime('%Y%m%d-%H%M%S')}.png"
    return (ObserverAction("page", "new_sheet", {"name": name}),
            f"on a new sheet (sheet {int(page.get('sheet', 1)) + 1}); the full one is saved as {name}")


def page_summary(page: dict[str, Any]) -> str:
    """What the page observer's status ``page`` says of the sheet in one line, e.g. "sheet 2, lines 1-3 of 5
    used, line 3 up to 84 mm of 180" (or "sheet 1, empty: 5 lines of 180 mm")."""
    lines = page.get("lines_mm") or [page["band_mm"]]
    ink_x = page.get("lines_ink_x_max_mm") or [page.get("ink_x_max_mm")]
    sheet = int(page.get("sheet", 1))
    length = float(lines[0][2]) - float(lines[0][0])
    used = [i for i, x in enumerate(ink_x) if x is not None]
    if not used:
        return f"sheet {sheet}, empty: {len(lines)} lines of {length:.0f} mm"
    k = used[-1]
    x0, _, x1, _ = (float(v) for v in lines[k])
    span = "line 1" if k == 0 else f"lines 1-{k + 1}"
    return (f"sheet {sheet}, {span} of {len(lines)} used, line {k + 1} up to {float(ink_x[k]) - x0:.0f} mm of "
            f"{x1 - x0:.0f}")


def used_region_mm(page: dict[str, Any]) -> tuple[float, float, float, float]:
    """The part of the sheet the writing used, page mm (x0, y0, x1, y1): its whole width, from its top down to the
    bottom of the last line with ink (the whole sheet when none has any): what a picture of the page shows."""
    W, H = (float(v) for v in page["size_mm"])
    lines = page.get("lines_mm") or [page["band_mm"]]
    ink_x = page.get("lines_ink_x_max_mm") or [page.get("ink_x_max_mm")]
    used = [i for i, x in enumerate(ink_x) if x is not None]
    return (0.0, float(lines[used[-1]][1]) if used else 0.0, W, H)


class PageObserver(Observer):
    """The ink on the page: strokes in page mm, with the simulation time each began."""

    name = "page"
    description = "the ink the pen leaves on the page (page mm), and pictures of it"

    def __init__(self, config: dict[str, Any] | None = None):
        super().__init__(config)
        # every control step (500 Hz): at 100 Hz a fast stroke's ink points were 2 mm apart, and the ink drawn
        # as their chords lay a tenth of a millimetre and more inside every curve the pen went round
        self.ink = InkRecorder(rate_hz=float(self.config.get("ink_hz", 500.0)))
        self.starts: list[float] = []  # simulation time each stroke began
        # a demonstration is drawn on a teaching sheet laid over the page (a fresh one each time), never on the
        # writing lines: the teacher's ink of every lesson stacked on one spot of the page into a scribble
        self.sheet = InkRecorder(rate_hz=self.ink.rate_hz)
        self.sheet_starts: list[float] = []
        self._teaching = False
        #: how many times each layer was cleared: a viewer of the marks (``marks_since``) starts it afresh then
        self.generations = {"page": 0, "teaching": 0}
        self.sheet_no = 1  # which sheet the page is, counting the new ones taken since the group started
        self.line_mm = float(self.config.get("line_mm", LINE_MM))
        self.margins_mm = tuple(float(v) for v in self.config.get("margins_mm", MARGINS_MM))

    def on_demonstration(self, active: bool) -> None:
        if active:
            self.sheet.clear()
            self.sheet_starts = []
            self.generations["teaching"] += 1
        self._teaching = active

    def update(self, physics: Any) -> None:
        ink, starts = (self.sheet, self.sheet_starts) if self._teaching else (self.ink, self.starts)
        n = ink.n_strokes
        ink.update(physics)
        if ink.n_strokes > n:
            starts.append(physics.time)

    def _sheet(self, args: dict[str, Any]) -> InkRecorder:
        which = args.get("sheet") or "page"
        if which not in ("page", "teaching"):
            raise ValueError(f"sheet must be 'page' or 'teaching', not {which!r}")
        return self.ink if which == "page" else self.sheet

    def status(self, physics: Any) -> dict[str, Any]:
        surface = physics.spec.surface()
        lines = writing_lines_mm(surface, line_mm=self.line_mm, margins_mm=self.margins_mm)
        origin, R = physics.surface_placement()
        strokes = self.ink.strokes
        xs = [float(s[:, 0].max()) for s in strokes if len(s)]
        # each line's rightmost ink: a stroke belongs to the line its middle height falls in
        lines_x: list[float | None] = []
        for (_, y0, _, y1) in lines:
            on = [float(s[:, 0].max()) for s in strokes if len(s) and y0 <= float(np.median(s[:, 1])) < y1]
            lines_x.append(max(on) if on else None)
        return {"origin": origin.tolist(), "rotation": R.tolist(), "size_mm": list(surface.size_mm),
                "band_mm": list(surface.reach_mm), "n_strokes": len(strokes),
                "ink_x_max_mm": max(xs) if xs else None,
                "lines_mm": [list(b) for b in lines], "lines_ink_x_max_mm": lines_x, "sheet": self.sheet_no}

    def read(self, t_from: float | None = None, t_to: float | None = None) -> dict[str, Any]:
        lo = -np.inf if t_from is None else float(t_from)
        hi = np.inf if t_to is None else float(t_to)
        sel = [(s, t) for s, t in zip(self.ink.strokes, self.starts) if lo - 1e-9 <= t <= hi + 1e-9]
        return {"strokes": [s.tolist() for s, _ in sel], "starts": [t for _, t in sel], "rate_hz": self.ink.rate_hz}

    def clear(self) -> dict[str, Any]:
        n = self.ink.n_strokes
        self.ink.clear()
        self.starts = []
        self.generations["page"] += 1
        return {"cleared_strokes": n}

    def marks_since(self, cursor: dict[str, tuple[int, int, int]] | None
                    ) -> tuple[dict[str, tuple[int, int, int]], list[dict[str, Any]]]:
        """The ink laid on the page and on the teaching sheet since ``cursor`` (None: all of it), for the
        actuator's ``marks/page`` (``isac view``): the new cursor, and per sheet ``{"layer", "generation",
        "runs": [(stroke, first new point, points mm)]}``. A sheet cleared since starts again from its first
        stroke, with its new generation."""
        cursor = dict(cursor or {})
        layers = []
        for layer, ink in (("page", self.ink), ("teaching", self.sheet)):
            gen = self.generations[layer]
            g0, n, k = cursor.get(layer, (-1, 0, 0))
            if g0 != gen:
                n = k = 0
            runs = ink.since(n, k)
            if runs or g0 != gen:
                layers.append({"layer": layer, "generation": gen, "runs": runs})
            cursor[layer] = (gen, *ink.cursor)
        return cursor, layers

    def op_new_sheet(self, args: dict[str, Any], ctx: ObserverContext) -> dict[str, Any]:
        """Take a new sheet: the page saved as a PNG in the group's data directory (``name``, default
        ``pages/sheet-NNNN.png``; never over a file already there), then cleared. A blank sheet is kept:
        nothing saved, no new sheet (``path`` None)."""
        if not self.ink.n_strokes:
            return {"path": None, "saved_strokes": 0, "sheet": self.sheet_no}
        path = ctx.path(str(args.get("name") or f"pages/sheet-{self.sheet_no:04d}.png"))
        k = 1
        while path.exists():  # a group started again on the same data directory: keep what is there
            k += 1
            path = path.with_name(f"{path.stem.rsplit('~', 1)[0]}~{k}{path.suffix}")
        n = self.ink.n_strokes
        render_page_png(self.ink.strokes, path)
        self.clear()
        self.sheet_no += 1
        return {"path": str(path), "saved_strokes": n, "sheet": self.sheet_no}

    def op_sheet(self, args: dict[str, Any], ctx: ObserverContext) -> dict[str, Any]:
        """The teaching sheet's ink (the last demonstration's), as :meth:`read` gives the page's."""
        return {"strokes": [s.tolist() for s in self.sheet.strokes], "starts": list(self.sheet_starts),
                "rate_hz": self.sheet.rate_hz}

    def op_save(self, args: dict[str, Any], ctx: ObserverContext) -> dict[str, Any]:
        """A PNG of the page (or ``sheet="teaching"``) in the group's data directory (``name``, default
        ``page.png``)."""
        ink = self._sheet(args)
        path = ctx.path(str(args.get("name") or "page.png"))
        render_page_png(ink.strokes, path, region_mm=args.get("region_mm"))
        return {"path": str(path), "n_strokes": ink.n_strokes}

    def op_png(self, args: dict[str, Any], ctx: ObserverContext) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The PNG itself, as bytes (``arrays["png"]``), for a client to write where it likes."""
        ink = self._sheet(args)
        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / "page.png"
            render_page_png(ink.strokes, p, region_mm=args.get("region_mm"))
            data = np.frombuffer(p.read_bytes(), dtype=np.uint8)
        return {"n_strokes": ink.n_strokes, "bytes": int(data.size)}, {"png": data}

    def op_export(self, args: dict[str, Any], ctx: ObserverContext) -> dict[str, Any]:
        """The ink (of the page, or ``sheet="teaching"``) as one record of the shared digit format (mm, y up)."""
        ink = self._sheet(args)
        which = args.get("sheet") or "page"
        return {"record": to_jsonl_record(ink.strokes, rate_hz=ink.rate_hz or 100.0, id=f"sim/{which}#0",
                                          label="")}
