"""A reader of digit pictures, apart from the recogniser the robot labels and rehearses with.

It sees pixels only: the ink drawn as ``isac page save`` draws it (:func:`isac_handwriting.ink.render_page_png`,
read back from the PNG), cut around the ink and scaled into a 20 px box centred in 28 x 28 (the MNIST
convention). No stroke order, no pen path, nothing of the robot's own recogniser. It is trained on pictures
of the shared digits of writers that are not held out, drawn at the size the arm writes, so reading the
arm's page with it is a second opinion of what a person would read.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.base import BaseEstimator, ClassifierMixin

__all__ = ["PictureReader", "picture_of", "train_picture_reader"]

SIDE = 28
BOX = 20


def picture_of(strokes_mm: Sequence[ArrayLike], *, px_per_mm: float = 4.0, pen_width_mm: float = 0.5,
               workdir: str | Path | None = None) -> NDArray[np.float64]:
    """The 28 x 28 picture (ink 1, paper 0) of strokes on the page, through the page's own PNG."""
    import cv2

    from ..ink import render_page_png

    pts = np.concatenate([np.asarray(s, float).reshape(-1, 2) for s in strokes_mm if len(s)]) \
        if any(len(s) for s in strokes_mm) else np.zeros((0, 2))
    if not len(pts):
        return np.zeros((SIDE, SIDE))
    lo, hi = pts.min(0) - 2.0, pts.max(0) + 2.0
    with tempfile.TemporaryDirectory(dir=workdir) as d:
        p = render_page_png(strokes_mm, Path(d) / "ink.png", region_mm=(lo[0], lo[1], hi[0], hi[1]),
                            px_per_mm=px_per_mm, pen_width_mm=pen_width_mm)
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    ink = np.clip((200.0 - img.astype(float)) / 160.0, 0.0, 1.0)  # the grid (>= 225) is paper
    rows, cols = np.flatnonzero(ink.max(1) > 0.3), np.flatnonzero(ink.max(0) > 0.3)
    if not len(rows):
        return np.zeros((SIDE, SIDE))
    crop = ink[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    h, w = crop.shape
    # the reader's own eyesight: a stroke of the page's pen is ~1/80 of a digit's height, which the 20 px box
    # would thin to nothing; thickening it to ~1/10 first is what a reader of small pictures needs
    r = max(1, int(round(max(h, w) / 40)))
    crop = cv2.dilate(crop, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    s = BOX / max(h, w)
    small = cv2.resize(crop, (max(1, int(round(w * s))), max(1, int(round(h * s)))), interpolation=cv2.INTER_AREA)
    out = np.zeros((SIDE, SIDE))
    y0, x0 = (SIDE - small.shape[0]) // 2, (SIDE - small.shape[1]) // 2
    out[y0:y0 + small.shape[0], x0:x0 + small.shape[1]] = small
    # centre of mass at the centre, as MNIST does
    m = out.sum()
    if m > 0:
        cy, cx = (np.arange(SIDE) @ out.sum(1)) / m, (np.arange(SIDE) @ out.sum(0)) / m
        M = np.float32([[1, 0, SIDE / 2 - 0.5 - cx], [0, 1, SIDE / 2 - 0.5 - cy]])
        out = cv2.warpAffine(out, M, (SIDE, SIDE))
    return out


def _gradient_histograms(X: NDArray, cells: int = 7, bins: int = 9) -> NDArray:
    # histograms of oriented gradients (cells x cells of 4 px, unsigned orientation), each picture normalised:
    # on held-out writers' demonstrations they read 94.8 % where the raw pixels read 89.5 % (same classifier)
    out = np.empty((len(X), cells * cells * bins))
    c = SIDE // cells
    for n, x in enumerate(X):
        gy, gx = np.gradient(x)
        mag = np.hypot(gx, gy)
        b = np.minimum(((np.arctan2(gy, gx) % np.pi) / np.pi * bins).astype(int), bins - 1)
        cell = (np.arange(SIDE)[:, None] // c) * cells + (np.arange(SIDE)[None, :] // c)
        f = np.bincount((cell * bins + b).ravel(), mag.ravel(), cells * cells * bins)
        out[n] = f / (np.linalg.norm(f) + 1e-6)
    return out


class PictureReader(ClassifierMixin, BaseEstimator):
    """An RBF support-vector classifier of 28 x 28 digit pictures, on their gradient histograms."""

    def __init__(self, C: float = 10.0):
        self.C = C

    def fit(self, X: ArrayLike, y: ArrayLike) -> "PictureReader":
        from sklearn.svm import SVC

        X = np.asarray(X, float).reshape(-1, SIDE, SIDE)
        self.model_ = SVC(C=self.C, gamma="scale").fit(_gradient_histograms(X), np.asarray(y))
        self.classes_ = self.model_.classes_
        return self

    def predict(self, X: ArrayLike) -> NDArray:
        X = np.asarray(X, float).reshape(-1, SIDE, SIDE)
        return self.model_.predict(_gradient_histograms(X))


def train_picture_reader(data: str | Path | None = None, *, per_label: int = 800, seed: int = 0,
                         height_mm: float = 40.0) -> tuple[PictureReader, dict[str, Any]]:
    """Fit a :class:`PictureReader` on pictures of the shared digits of writers not held out.

    Raises ``FileNotFoundError`` when the shared file is not there (a clone with nothing beside it): the
    shipped digits are all of held-out writers, kept for testing."""
    from isac_handwriting.strokes import is_held_out, load_characters, shared_data_file

    path = Path(data) if data is not None else shared_data_file()
    if path is None or not Path(path).exists():
        raise FileNotFoundError("the picture reader trains on the shared digits (../shared/data or "
                                "$ISAC_UNIPEN), which are not here")
    rng = np.random.default_rng(seed)
    by: dict[str, list[Any]] = {}
    for d in load_characters(path):
        if not is_held_out(d.writer):
            by.setdefault(d.label, []).append(d)
    X, y = [], []
    with tempfile.TemporaryDirectory() as work:
        for label, ds in sorted(by.items()):
            for i in rng.permutation(len(ds))[:per_label]:
                strokes = ds[i].strokes_mm()
                pts = np.concatenate(strokes)
                # drawn at the size the arm writes (by its larger side: a dot or a dash stays small)
                k = height_mm / max(float(np.ptp(pts[:, 1])), float(np.ptp(pts[:, 0])), 1.0)
                X.append(picture_of([s * k for s in strokes], workdir=work))
                y.append(label)
    reader = PictureReader().fit(np.asarray(X), np.asarray(y))
    return reader, {"data": str(path), "n_train": len(y), "per_label": per_label,
                    "writers": len({d.writer for ds in by.values() for d in ds})}
