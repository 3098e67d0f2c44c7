"""The reader features of ink: path, direction maps and gradient histograms (what the digit and letter readers
read), and the jitter and warp of strokes their training data is augmented with.

The digit reader: a small ensemble of networks on picture, path and direction features of the ink.

Through the arm the knowledge model comes out upright (the body's joint-space reference aligns it, see
:func:`~isac_handwriting.models.body_reference`), so, unlike the template recogniser, the reader does not search
the 8 orientations: it reads the ink as it lies, and what the arm does to it (the rare flipped or
sheared embedding, the contact's clipped stroke ends) is in its training data, knowledge models of
real digits taught through the arm. Three views of the same ink, each one a classic of online
handwriting:

* the **path**: resampled by arc length to :data:`N_POINTS` points (position, direction of writing,
  pen-up flag), the order of writing kept;
* **direction maps**: the direction of writing (8 bins) accumulated on a 7 x 7 grid, soft in position
  and angle, which sees the shape like a picture but keeps which way each part was written;
* **gradient histograms** of a 28 x 28 picture of the ink (what a reader of the page sees);

and the aspect ratio and stroke count. On the validation writers' knowledge models each view alone
reads 95-97 %, the three together 97-98 % (``build_reader`` prints the figures it fits with).

The classifier is a mean of one-hidden-layer ReLU networks (scikit-learn's ``MLPClassifier``), one per entry
of ``views``, trained by Adam with a cosine learning-rate schedule on the knowledge models, on jittered copies
of them (:func:`jitter_strokes`: rotation, shear and aspect, as the arm and the writers vary them) and on
the writers' own pen paths; loading the shipped file and reading a model take milliseconds.

:func:`ink_picture` is the 28 x 28 picture both the gradient histograms and the picture network
(:class:`~isac_handwriting.reading.PictureNet`) see.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

import cv2

from ._features import N_POINTS, path_features
from ._ink import normalise_strokes

__all__ = ["N_READER_FEATURES", "SIDE", "VIEWS", "ink_picture", "jitter_strokes", "reader_features", "warp_strokes"]

SIDE, _BOX = 28, 22  # the picture: 28 x 28 px, the ink's larger side 22 px


_GRID, _NDIR = 7, 8  # direction maps: 7 x 7 cells, 8 directions of writing
_CELLS, _BINS = 7, 9  # gradient histograms: 7 x 7 cells of 4 px, 9 unsigned orientations
N_READER_FEATURES = N_POINTS * 5 + _GRID * _GRID * _NDIR + _CELLS * _CELLS * _BINS + 2
"""Length of :func:`reader_features`."""

_n_path, _n_dirs, _n_hog = N_POINTS * 5, _GRID * _GRID * _NDIR, _CELLS * _CELLS * _BINS
_PART = {"path": np.arange(0, _n_path), "dirs": np.arange(_n_path, _n_path + _n_dirs),
         "picture": np.arange(_n_path + _n_dirs, _n_path + _n_dirs + _n_hog),
         "shape": np.arange(N_READER_FEATURES - 2, N_READER_FEATURES)}
#: the features each kind of member sees ("all": every one; "picture": no order of writing at all)
VIEWS: dict[str, np.ndarray] = {
    "all": np.arange(N_READER_FEATURES),
    "picture": np.r_[_PART["picture"], _PART["shape"]],
    "dirs": np.r_[_PART["dirs"], _PART["shape"]],
    "path": np.r_[_PART["path"], _PART["shape"]],
}


def _picture(strokes: list[NDArray]) -> NDArray:
    # the picture both readers see: the picture network's input, the digit reader's gradient histograms
    up = 4  # drawn 4x larger with anti-aliasing, then averaged down: a thin pen stays visible
    img = np.zeros((SIDE * up, SIDE * up), np.uint8)
    for st in normalise_strokes(strokes):
        p = np.stack([st[:, 0] * _BOX * up + SIDE * up / 2, -st[:, 1] * _BOX * up + SIDE * up / 2], 1)
        cv2.polylines(img, [np.round(p * 4).astype(np.int32).reshape(-1, 1, 2)], False, 255, 2 * up,
                      cv2.LINE_AA, shift=2)
    return cv2.resize(img, (SIDE, SIDE), interpolation=cv2.INTER_AREA).astype(float) / 255.0


def ink_picture(strokes: list[ArrayLike]) -> NDArray:
    """The 28 x 28 picture of upright ink (the digit reader's: larger side 22 px, anti-aliased, in [0, 1]).

    Parameters
    ----------
    strokes : list of arrays of shape (n_i, 2)
        Pen-down strokes, y up, any scale and offset.

    Returns
    -------
    picture : float32 array of shape (SIDE, SIDE)
    """
    return _picture([np.asarray(s, float).reshape(-1, 2) for s in strokes if len(s)]).astype(np.float32)


def _direction_maps(feats: NDArray) -> NDArray:
    xy, d = feats[feats[:, 4] == 0, :2], feats[feats[:, 4] == 0, 2:4]
    if not len(xy):
        return np.zeros(_GRID * _GRID * _NDIR)
    g = (xy + 0.5) * (_GRID - 1)  # normalised ink spans [-0.5, 0.5]
    i0 = np.clip(np.floor(g).astype(int), 0, _GRID - 2)
    fr = np.clip(g - i0, 0.0, 1.0)
    ang = np.arctan2(d[:, 1], d[:, 0]) % (2 * np.pi) / (2 * np.pi) * _NDIR
    a0 = np.floor(ang).astype(int) % _NDIR
    af = ang - np.floor(ang)
    out = np.zeros((_GRID, _GRID, _NDIR))
    # trilinear votes: a point between cells, or between two directions, counts for both
    for dx in (0, 1):
        wx = fr[:, 0] if dx else 1 - fr[:, 0]
        for dy in (0, 1):
            wy = fr[:, 1] if dy else 1 - fr[:, 1]
            for da in (0, 1):
                np.add.at(out, (i0[:, 0] + dx, i0[:, 1] + dy, (a0 + da) % _NDIR),
                          wx * wy * (af if da else 1 - af))
    out = out.ravel()
    return out / (np.linalg.norm(out) + 1e-9)


def _gradient_histogram(x: NDArray) -> NDArray:
    gy, gx = np.gradient(x)
    b = np.minimum(((np.arctan2(gy, gx) % np.pi) / np.pi * _BINS).astype(int), _BINS - 1)
    c = SIDE // _CELLS
    cell = (np.arange(SIDE)[:, None] // c) * _CELLS + (np.arange(SIDE)[None, :] // c)
    f = np.bincount((cell * _BINS + b).ravel(), np.hypot(gx, gy).ravel(), _CELLS * _CELLS * _BINS)
    return f / (np.linalg.norm(f) + 1e-6)


def reader_features(strokes: list[ArrayLike]) -> NDArray[np.float64]:
    """The reader's description of ink, upright: path, direction maps, gradient histograms, shape.

    Parameters
    ----------
    strokes : list of arrays of shape (n_i, 2)
        Pen-down strokes in time order, y up, any scale and offset.

    Returns
    -------
    features : array of shape (N_READER_FEATURES,)
    """
    strokes = [np.asarray(s, float).reshape(-1, 2) for s in strokes if len(s)]
    path = path_features(strokes, N_POINTS)
    dense = path_features(strokes, 128)  # the direction maps want the ink densely sampled
    allp = np.concatenate(strokes)
    w, h = np.ptp(allp, 0) + 1e-9
    shape = [np.log(h / w) / 3.0, min(len(strokes), 4) / 4.0]
    return np.concatenate([path.ravel(), _direction_maps(dense), _gradient_histogram(_picture(strokes)), shape])


def jitter_strokes(strokes: list[NDArray], rng: np.random.Generator, *, rotation: float = 0.08,
                   shear: float = 0.12, aspect: float = 0.12) -> list[NDArray]:
    """A random small affine change of ink (rotation, shear, aspect, in radians / log units, 1 sd)."""
    a, s, k = rng.normal(0, rotation), rng.normal(0, shear), np.exp(rng.normal(0, aspect))
    A = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) @ np.array([[k, s], [0.0, 1.0 / k]])
    return [np.asarray(st, float) @ A.T for st in strokes]


def warp_strokes(strokes: list[NDArray], rng: np.random.Generator, *, strength: float = 0.05) -> list[NDArray]:
    """A random smooth elastic distortion of ink: each point moves by a field interpolated (Gaussian bumps,
    0.35 of the ink's size wide) from random displacements of 1 sd ``strength`` (of the ink's larger side) at
    the 3 x 3 grid of the ink's box: a loop grows or shrinks, a stroke bends, which no affine change does.
    Returns the strokes normalised (:func:`normalise_strokes`) and distorted."""
    grid = np.stack(np.meshgrid(np.linspace(-0.5, 0.5, 3), np.linspace(-0.5, 0.5, 3)), -1).reshape(-1, 2)
    v = rng.normal(0, strength, (9, 2))
    out = []
    for p in normalise_strokes(strokes):
        g = np.exp(-((p[:, None, :] - grid[None]) ** 2).sum(-1) / (2 * 0.35 ** 2))
        out.append(p + (g / g.sum(1, keepdims=True)) @ v)
    return out
