"""Ink from a knowledge model: validation, strokes, normalisation and rendering.

OpenCV is imported by the renderers only: the strokes and their normalisation are numpy, and a teacher that
compares paths (the actuator's process) loads no OpenCV for them.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MIN_INK_POINTS", "ink_strokes", "normalise_strokes", "render_knowledge",
           "render_strokes"]

MIN_INK_POINTS = 5
"""Fewer pen-down samples than this cannot be a digit: the recognisers refuse them."""

_ERR_SHAPE = "knowledge model Y: expected an array of shape (N, 2), got shape {shape}"
_ERR_PEN = ("knowledge model pen_down: expected a bool array of shape ({n},) matching Y, got "
            "shape {shape}")
_ERR_NAN = ("knowledge model Y: expected finite values, got {bad} NaN/inf entries; drop or "
            "interpolate the bad samples before recognition")
_ERR_FEW = ("knowledge model: expected at least {need} pen-down (ink) samples, got {got}; check "
            "the contact percepts (pen_down) of this demonstration")
_ERR_FLAT = ("knowledge model: the ink has no extent (all pen-down samples at one point); "
             "nothing to recognise")


def ink_strokes(Y: np.ndarray, pen_down: np.ndarray) -> list[np.ndarray]:
    """Validate a knowledge model and split its ink into pen-down strokes.

    Parameters
    ----------
    Y : array of shape (N, 2)
        Spatial-ISOMAP embedding, in time order.
    pen_down : bool array of shape (N,)
        Pen contact per sample.

    Returns
    -------
    strokes : list of arrays of shape (n_i, 2)
        Maximal runs of consecutive pen-down samples, in time order.

    Raises
    ------
    ValueError
        Wrong shapes, NaN/inf, fewer than :data:`MIN_INK_POINTS` ink samples, or no extent.
    """
    Y = np.asarray(Y, dtype=float)
    if Y.ndim != 2 or Y.shape[1] != 2:
        raise ValueError(_ERR_SHAPE.format(shape=Y.shape))
    pen = np.asarray(pen_down)
    if pen.shape != (len(Y),):
        raise ValueError(_ERR_PEN.format(n=len(Y), shape=pen.shape))
    pen = pen.astype(bool)
    bad = int((~np.isfinite(Y)).sum())
    if bad:
        raise ValueError(_ERR_NAN.format(bad=bad))
    n_ink = int(pen.sum())
    if n_ink < MIN_INK_POINTS:
        raise ValueError(_ERR_FEW.format(need=MIN_INK_POINTS, got=n_ink))
    edges = np.diff(np.concatenate([[0], pen.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    strokes = [Y[a:b] for a, b in zip(starts, ends)]
    ink = Y[pen]
    if float(np.ptp(ink, axis=0).max()) <= 1e-12:
        raise ValueError(_ERR_FLAT)
    return strokes


def normalise_strokes(strokes: list[np.ndarray]) -> list[np.ndarray]:
    """Centre the ink's bounding box at 0 and scale its larger side to 1 (aspect kept).

    Both steps commute with the 8 orientations, so normalising first and orienting after
    gives the same result as the other way round.
    """
    allp = np.concatenate(strokes)
    lo, hi = allp.min(0), allp.max(0)
    c, s = (lo + hi) / 2, float(max(hi - lo))
    return [(st - c) / s for st in strokes]


def render_strokes(strokes: list[np.ndarray], *, size: int = 64, margin: int = 6,
                   thickness: int = 2, dilate: int = 1) -> np.ndarray:
    """Draw normalised strokes (centred, larger side 1, y up) black on white.

    Returns
    -------
    img : uint8 array of shape (size, size)
    """
    import cv2

    img = np.full((size, size), 255, np.uint8)
    scale = size - 2 * margin - thickness
    for st in strokes:
        # image rows grow downwards while y points up
        px = np.round((st[:, 0] + 0.5) * scale + margin + thickness / 2)
        py = np.round((0.5 - st[:, 1]) * scale + margin + thickness / 2)
        pts = np.stack([px, py], 1).astype(np.int32).reshape(-1, 1, 2)
        if len(pts) == 1:
            cv2.circle(img, tuple(int(v) for v in pts[0, 0]), max(thickness // 2, 1), 0, -1)
        else:
            cv2.polylines(img, [pts], False, 0, thickness, lineType=cv2.LINE_AA)
    if dilate > 0:
        # the paper dilates the knowledge picture before recognition: ink is the minimum,
        # so dilating the ink is eroding the white page
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate + 1, 2 * dilate + 1))
        img = cv2.erode(img, k)
    return img


def render_knowledge(Y: np.ndarray, pen_down: np.ndarray, *, size: int = 64,
                     dilate: int = 1, thickness: int = 2, margin: int = 6) -> np.ndarray:
    """Render a knowledge model as a picture: ink only, normalised, dilated, black on white.

    Parameters
    ----------
    Y : array of shape (N, 2)
        Spatial-ISOMAP embedding in time order.
    pen_down : bool array of shape (N,)
        Pen-up samples are left out; consecutive pen-down samples are joined by lines.
    size : int
        Side of the square picture in pixels.
    dilate : int
        Radius in pixels of the dilation of the ink (0: none).

    Returns
    -------
    img : uint8 array of shape (size, size)
        0 = ink, 255 = paper. The picture is in the embedding's own orientation (one of 8).
    """
    strokes = normalise_strokes(ink_strokes(Y, pen_down))
    return render_strokes(strokes, size=size, margin=margin, thickness=thickness,
                          dilate=dilate)
