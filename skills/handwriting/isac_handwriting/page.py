"""The page: its observer, which keeps the ink, and its writing lines.

:class:`PageObserver` (``isac_arch.observers: page``) watches the pen every control step and keeps the ink
on the page, each stroke stamped with the simulation time it began; it is read through the actuator
(``actuator.query observe {"observer": "page", "op": ...}``: ``read``, ``clear``, ``save``, ``png``,
``export``, ``sheet``) and attached to the rehearsal's private physics. A demonstration's ink goes on a teaching
sheet, not the page (``sheet``; ``save``/``png``/``export`` with ``{"sheet": "teaching"}``).
The library registers the observer itself (``isac_arch.observers: page``), for the digits and the letters alike.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from isac_arch.skills import Observer, ObserverContext

from .ink import InkRecorder, render_page_png, to_jsonl_record

__all__ = ["PageObserver", "writing_lines_mm"]

def writing_lines_mm(surface: Any) -> tuple[tuple[float, float, float, float], ...]:
    """The lines of the page, top to bottom (page mm: x_min, y_min, x_max, y_max; y up the page): the body's
    reach on its surface first, then one as tall below it where the sheet has room. On the ISAC arm a 40 mm digit
    is in reach across each (a 40 mm "0" was checked at centres x = 45..165 mm, y = 90 and 150 mm), and the
    rehearsal judges every plan anyway."""
    x0, y0, x1, y1 = (float(v) for v in surface.reach_mm)
    lines = [(x0, y0, x1, y1)]
    if y0 - (y1 - y0) >= 0.0:
        lines.append((x0, y0 - (y1 - y0), x1, y0))
    return tuple(lines)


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

    def on_demonstration(self, active: bool) -> None:
        if active:
            self.sheet.clear()
            self.sheet_starts = []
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
        lines = writing_lines_mm(surface)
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
                "lines_mm": [list(b) for b in lines], "lines_ink_x_max_mm": lines_x}

    def read(self, t_from: float | None = None, t_to: float | None = None) -> dict[str, Any]:
        lo = -np.inf if t_from is None else float(t_from)
        hi = np.inf if t_to is None else float(t_to)
        sel = [(s, t) for s, t in zip(self.ink.strokes, self.starts) if lo - 1e-9 <= t <= hi + 1e-9]
        return {"strokes": [s.tolist() for s, _ in sel], "starts": [t for _, t in sel], "rate_hz": self.ink.rate_hz}

    def clear(self) -> dict[str, Any]:
        n = self.ink.n_strokes
        self.ink.clear()
        self.starts = []
        return {"cleared_strokes": n}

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
