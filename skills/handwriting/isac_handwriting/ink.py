"""Ink: where the pen tip touched the paper, as strokes on the page, and the page as a picture.

:class:`InkRecorder` is fed from the physics at every control step
(``recorder.update(physics)``) and samples the pen at ``rate_hz``; a stroke runs while the
pen touches the paper: its contact force passes 0.02 N, or its tip is in the paper
(:meth:`~isac_arch.body.BodyPhysics.tool_in_surface`; the soft contact can report no force for a
step with the tip 0.2 mm deep). :func:`to_jsonl_record` writes the strokes in the shared digit
format (mm, ``mm_per_unit`` 1.0, y up the page), which :func:`isac_handwriting.strokes.load_characters`
reads back. :func:`render_page_png` draws a page with OpenCV.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from isac_handwriting.strokes import write_jsonl  # the shared digit format, written where it is read
from isac_arch.body.physics import BodyPhysics

#: the sheet a page picture shows when not told its size (the surfaces of bodies say theirs)
A4_MM: tuple[float, float] = (210.0, 297.0)

__all__ = ["InkRecorder", "to_jsonl_record", "write_jsonl", "render_page_png", "stroke_lifts", "resample_strokes",
           "nearest_mm"]

_ERR_RATE = "rate_hz must be positive, got {got!r}."
_ERR_STROKE = "stroke {i} must have shape (n, 2) in mm, got shape {shape}."


class InkRecorder:
    """Collect ink strokes (page mm) from the physics.

    Parameters
    ----------
    rate_hz : float, optional
        Sampling rate of the ink (points of one stroke are 1/rate_hz s apart). Default:
        every control step (the physics rate, set at the first update), so even a fast
        flick at a stroke's end leaves its ink.
    """

    def __init__(self, rate_hz: float | None = None) -> None:
        if rate_hz is not None and not rate_hz > 0:
            raise ValueError(_ERR_RATE.format(got=rate_hz))
        self.rate_hz: float | None = None if rate_hz is None else float(rate_hz)
        self._strokes: list[list[tuple[float, float]]] = []
        self._current: list[tuple[float, float]] | None = None
        self._next_t: float | None = None

    def clear(self) -> None:
        """Forget every stroke."""
        self._strokes = []
        self._current = None
        self._next_t = None

    def update(self, physics: BodyPhysics) -> None:
        """Look at the pen now (call at every control step; samples at ``rate_hz``)."""
        t = physics.time
        if self.rate_hz is None:
            self.rate_hz = 1.0 / physics.timestep
        if self._next_t is None:
            self._next_t = t
        if t + 1e-9 < self._next_t:
            return
        self._next_t += 1.0 / self.rate_hz
        if self._next_t <= t:  # fell behind (caller skipped steps): resynchronise
            self._next_t = t + 1.0 / self.rate_hz
        if physics.tool_touches():  # a contact force above the threshold, or the tip in the surface
            if self._current is None:
                self._current = []
                self._strokes.append(self._current)
            self._current.append(physics.tool_xy_on_surface())
        else:
            self._current = None

    def extend(self, t: ArrayLike, touching: ArrayLike, xy_mm: ArrayLike, *, rate_hz: float) -> None:
        """Many consecutive looks at the pen at once, ``rate_hz`` apart (each as :meth:`update` would see it, at
        the ink's own rate): times (N,), whether it touches the paper (N,), where on it (N, 2 or 3) mm (a teaching
        session's ``track``, every physics step of a rollout). The strokes are those of N updates."""
        if self.rate_hz is None:
            self.rate_hz = float(rate_hz)
        if abs(self.rate_hz - rate_hz) > 1e-6 * rate_hz:
            raise ValueError(f"these samples are {rate_hz} Hz apart, the ink samples at {self.rate_hz} Hz: feed it "
                             f"with update() at every step instead")
        on = np.asarray(touching, dtype=bool)
        if not on.size:
            return
        pts = np.asarray(xy_mm, dtype=float)[:, :2].tolist()
        edges = np.flatnonzero(np.diff(np.r_[0, on.astype(np.int8), 0]))
        for a, b in zip(edges[::2].tolist(), edges[1::2].tolist()):
            if a > 0 or self._current is None:  # a stroke begins (the first run may go on with the one under way)
                self._current = []
                self._strokes.append(self._current)
            self._current.extend(tuple(p) for p in pts[a:b])
        if not on[-1]:
            self._current = None
        self._next_t = float(np.asarray(t)[-1]) + 1.0 / self.rate_hz

    def since(self, n_strokes: int, n_points: int) -> list[tuple[int, int, list[list[float]]]]:
        """The ink laid since the recorder had ``n_strokes`` strokes, the last of them ``n_points`` long:
        ``(stroke index, first new point's index, the new points [x, y] mm)`` per stroke with new points."""
        out = []
        for k in range(max(n_strokes - 1, 0), len(self._strokes)):
            s = self._strokes[k]
            start = n_points if k == n_strokes - 1 else 0
            if len(s) > start:
                out.append((k, start, [[float(x), float(y)] for x, y in s[start:]]))
        return out

    @property
    def cursor(self) -> tuple[int, int]:
        """``(strokes, points of the last)``: where :meth:`since` takes up from."""
        return len(self._strokes), len(self._strokes[-1]) if self._strokes else 0

    @property
    def n_strokes(self) -> int:
        """How many strokes were begun (cheap: no copies; the observer looks at it every control step)."""
        return len(self._strokes)

    @property
    def strokes(self) -> list[NDArray[np.float64]]:
        """Ink strokes, each an array of shape (n_i, 2), page mm (copies)."""
        return [np.asarray(s, dtype=float).reshape(-1, 2) for s in self._strokes if s]


def to_jsonl_record(
    strokes: Sequence[ArrayLike],
    *,
    id: str = "sim/ink#0",
    writer: str = "sim/isac",
    label: str = "",
    rate_hz: float = 500.0,
    source: str = "sim",
    quality: str = "OK",
) -> dict:
    """One record of the shared digit format from ink strokes in mm.

    Pass ``rate_hz=recorder.rate_hz`` (the rate the ink was sampled at).

    Returns
    -------
    dict
        ``id, source, writer, label, quality, rate_hz, mm_per_unit (1.0), strokes, y_up``
        with strokes as lists of ``[x, y]`` in mm, y up the page (``"y_up": true``, see
        :mod:`isac_handwriting.strokes` on the y axis of the UNIPEN file).
    """
    out = []
    for i, s in enumerate(strokes):
        arr = np.asarray(s, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ValueError(_ERR_STROKE.format(i=i, shape=arr.shape))
        if len(arr):
            out.append(np.round(arr, 4).tolist())
    return {
        "id": id,
        "source": source,
        "writer": writer,
        "label": label,
        "quality": quality,
        "rate_hz": float(rate_hz),
        "mm_per_unit": 1.0,
        "strokes": out,
        "y_up": True,
    }


def render_page_png(
    strokes: Sequence[ArrayLike],
    path: str | Path,
    *,
    page_mm: tuple[float, float] = A4_MM,
    region_mm: tuple[float, float, float, float] | None = None,
    px_per_mm: float = 4.0,
    grid_mm: float = 10.0,
    pen_width_mm: float = 0.5,
    reference: Sequence[ArrayLike] | None = None,
) -> Path:
    """Draw strokes (page mm, y up) on a white page with a faint mm grid and save a PNG.

    Parameters
    ----------
    strokes : sequence of array-like of shape (n_i, 2)
        Ink, mm.
    path : str or Path
        Output PNG.
    page_mm : (float, float)
        Page size, mm (the whole page is drawn unless ``region_mm`` is given).
    region_mm : (x0, y0, x1, y1), optional
        Crop to this page region, mm.
    px_per_mm : float
        Scale.
    grid_mm : float
        Spacing of the faint grid (minor lines every mm when the scale allows).
    pen_width_mm : float
        Ink line width.
    reference : sequence of arrays, optional
        Drawn thin in light red under the ink (e.g. the teacher's strokes).

    Returns
    -------
    Path
    """
    import cv2

    x0, y0, x1, y1 = region_mm if region_mm is not None else (0.0, 0.0, page_mm[0], page_mm[1])
    W = int(round((x1 - x0) * px_per_mm))
    H = int(round((y1 - y0) * px_per_mm))
    img = np.full((H, W, 3), 255, dtype=np.uint8)

    def to_px(pts: NDArray) -> NDArray:
        u = (pts[:, 0] - x0) * px_per_mm
        v = (y1 - pts[:, 1]) * px_per_mm  # page y up -> image rows down
        return np.round(np.c_[u, v] * 16).astype(np.int32)  # 4 fractional bits (shift=4)

    if px_per_mm >= 3:
        for gx in np.arange(np.ceil(x0), x1 + 1e-9, 1.0):
            u = int(round((gx - x0) * px_per_mm))
            cv2.line(img, (u, 0), (u, H - 1), (246, 246, 246), 1)
        for gy in np.arange(np.ceil(y0), y1 + 1e-9, 1.0):
            v = int(round((y1 - gy) * px_per_mm))
            cv2.line(img, (0, v), (W - 1, v), (246, 246, 246), 1)
    for gx in np.arange(np.ceil(x0 / grid_mm) * grid_mm, x1 + 1e-9, grid_mm):
        u = int(round((gx - x0) * px_per_mm))
        cv2.line(img, (u, 0), (u, H - 1), (225, 225, 232), 1)
    for gy in np.arange(np.ceil(y0 / grid_mm) * grid_mm, y1 + 1e-9, grid_mm):
        v = int(round((y1 - gy) * px_per_mm))
        cv2.line(img, (0, v), (W - 1, v), (225, 225, 232), 1)
    if reference is not None:
        for s in reference:
            arr = np.asarray(s, dtype=float).reshape(-1, 2)
            if len(arr) >= 2:
                cv2.polylines(img, [to_px(arr)], False, (160, 160, 255), 1, cv2.LINE_AA, shift=4)
    thick = max(1, int(round(pen_width_mm * px_per_mm)))
    for s in strokes:
        arr = np.asarray(s, dtype=float).reshape(-1, 2)
        if len(arr) == 1:
            c = to_px(arr)[0]
            cv2.circle(img, (int(c[0]), int(c[1])), thick * 8, (40, 30, 20), -1, cv2.LINE_AA, shift=4)
        elif len(arr) >= 2:
            cv2.polylines(img, [to_px(arr)], False, (40, 30, 20), thick, cv2.LINE_AA, shift=4)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), img):
        raise OSError(f"cv2.imwrite could not write {p}; check that the folder exists and is writable.")
    return p


def resample_strokes(strokes: list[np.ndarray], step_mm: float = 0.2) -> np.ndarray:
    """The points of ``strokes`` (each (n, 2), page mm) every ``step_mm`` along each, as one (m, 2) array."""
    out = []
    for s in strokes:
        s = np.asarray(s, float)[:, :2]
        if len(s) == 1:
            out.append(s)
            continue
        seg = np.linalg.norm(np.diff(s, axis=0), axis=1)
        L = np.r_[0, np.cumsum(seg)]
        n = max(2, int(L[-1] / step_mm) + 1)
        u = np.linspace(0, L[-1], n)
        out.append(np.c_[np.interp(u, L, s[:, 0]), np.interp(u, L, s[:, 1])])
    return np.concatenate(out) if out else np.zeros((0, 2))


def nearest_mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each point of ``a`` to the nearest point of ``b``."""
    from scipy.spatial import cKDTree

    return cKDTree(b).query(a)[0]


def stroke_lifts(ink_starts: list[float], ink_lengths: list[int], rate_hz: float, plan_t: np.ndarray,
                 plan_pen: np.ndarray, t0: float, tol_s: float = 0.02) -> dict[str, int]:
    """How the ink's strokes sit in the plan's pen-down strokes (on the actuator's clock).

    ``lifts_inside`` counts the pen leaving the page inside a planned stroke (a planned stroke written as
    k pieces of ink has k - 1), ``missing`` the planned strokes that left no ink at all."""
    pen = np.asarray(plan_pen, bool)
    t_plan = np.asarray(plan_t, float) + t0
    edges = np.flatnonzero(np.diff(np.r_[0, pen.astype(np.int8), 0]))
    planned = [(t_plan[a], t_plan[min(b, len(t_plan)) - 1]) for a, b in zip(edges[::2], edges[1::2])]
    pieces = [(s, s + (n - 1) / rate_hz) for s, n in zip(ink_starts, ink_lengths)]
    lifts = missing = 0
    for a, b in planned:
        inside = [p for p in pieces if p[1] >= a - tol_s and p[0] <= b + tol_s]
        if not inside:
            missing += 1
        lifts += max(0, len(inside) - 1)
    return {"lifts_inside": lifts, "missing": missing, "planned": len(planned)}
