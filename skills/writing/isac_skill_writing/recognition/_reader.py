"""The digit reader: a small ensemble of networks on picture, path and direction features of the ink.

Through the arm the knowledge model comes out upright (the body's joint-space reference aligns it, see
:func:`~isac_skill_writing.models.body_reference`), so, unlike the template recogniser, the reader does not search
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

The classifier is a mean of one-hidden-layer ReLU networks, one per entry of ``views``, trained by Adam
with a cosine learning-rate schedule (:func:`._mlp.mlp_train`) on the knowledge models, on jittered copies
of them (:func:`jitter_strokes`: rotation, shear and aspect, as the arm and the writers vary them) and on
the writers' own pen paths; the forward pass is numpy, so loading the shipped file and reading a model take
milliseconds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.exceptions import NotFittedError

from ._cnn import SIDE as _SIDE  # the picture (28 x 28 px) the gradient histograms are taken of
from ._cnn import PictureNet, _picture
from ._features import N_POINTS, path_features
from ._ink import ink_strokes, normalise_strokes
from ._params import check_ranges

__all__ = ["DEFAULT_READER", "DigitReader", "N_READER_FEATURES", "VIEWS", "jitter_strokes", "reader_features",
           "warp_strokes"]

DEFAULT_READER = Path(__file__).resolve().parent.parent / "data" / "digit_reader.npz"

_GRID, _NDIR = 7, 8  # direction maps: 7 x 7 cells, 8 directions of writing
_CELLS, _BINS = 7, 9  # gradient histograms: 7 x 7 cells of 4 px, 9 unsigned orientations
_BATCH = 200  # training mini-batch (alpha is per batch, as scikit-learn's MLPClassifier counts it)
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

_ERR_FILE = ("digit reader file {path} not found; rebuild it with `OPENBLAS_NUM_THREADS=1 python -m "
             "isac_skill_writing.recognition.build_reader --data <the shared unipen-1a-dev.jsonl.gz>`")
_ERR_FEATURES = "DigitReader: expected features of shape (n, {want}), got shape {got}"
_ERR_PARAM = "DigitReader parameter {name}: expected {want}, got {got!r}"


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
    c = _SIDE // _CELLS
    cell = (np.arange(_SIDE)[:, None] // c) * _CELLS + (np.arange(_SIDE)[None, :] // c)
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


class DigitReader(ClassifierMixin, BaseEstimator):
    """A mean of small ReLU networks on :func:`reader_features`, standardised.

    Parameters
    ----------
    hidden : int
        Units of each network's hidden layer.
    views : tuple of str
        One network per entry, each on the features of that view (:data:`VIEWS`: "all", "picture",
        "dirs", "path"), each with its own seed; their probabilities are averaged.
    alpha : float
        L2 penalty of each network (per mini-batch of 200, as scikit-learn's ``MLPClassifier`` counts it).
    max_iter : int
        Adam epochs of each network (the learning rate falls from 1e-3 to 0 along a cosine).
    random_state : int
        Seed of the first network (the others: +1, +2, ...).
    """

    _parameter_constraints = {"hidden": (int, 1, 4096), "alpha": (float, 0.0, 10.0), "max_iter": (int, 1, 10_000)}

    def __init__(self, *, hidden: int = 256, views: tuple[str, ...] = ("all", "all", "dirs"), alpha: float = 1e-2,
                 max_iter: int = 40, random_state: int = 0) -> None:
        self.hidden = hidden
        self.views = views
        self.alpha = alpha
        self.max_iter = max_iter
        self.random_state = random_state

    def _check_params(self) -> None:
        check_ranges(self, _ERR_PARAM)
        if not self.views or any(v not in VIEWS for v in self.views):
            raise ValueError(_ERR_PARAM.format(name="views", want=f"a non-empty tuple of {sorted(VIEWS)}",
                                               got=self.views))

    @staticmethod
    def _check_X(X: ArrayLike) -> NDArray:
        X = np.asarray(X, float)
        if X.ndim != 2 or X.shape[1] != N_READER_FEATURES:
            raise ValueError(_ERR_FEATURES.format(want=N_READER_FEATURES, got=X.shape))
        return X

    def fit(self, X: ArrayLike, y: ArrayLike, sample_weight: ArrayLike | None = None) -> "DigitReader":
        """Fit on features of shape (n, N_READER_FEATURES) and digits 0-9 of shape (n,); ``sample_weight``
        (n,) weighs each one's loss (``build_reader`` weighs writers by their number of digits)."""
        from ._mlp import mlp_train

        self._check_params()
        X = self._check_X(X)
        y = np.asarray(y).astype(int)
        if sample_weight is not None:
            sample_weight = np.asarray(sample_weight, float)
            if sample_weight.shape != y.shape or not np.all(np.isfinite(sample_weight)) or np.any(sample_weight < 0) \
                    or not sample_weight.sum() > 0:
                raise ValueError(f"DigitReader.fit: expected finite non-negative sample weights of shape {y.shape}, "
                                 f"not all 0; got shape {sample_weight.shape}")
        if set(np.unique(y)) != set(range(10)):
            raise ValueError(f"DigitReader.fit: expected every digit 0-9 among the labels, got {sorted(set(y))}")
        self.mean_ = X.mean(0)
        self.scale_ = X.std(0) + 1e-6
        Z = ((X - self.mean_) / self.scale_).astype(np.float32)
        self.coefs_ = []
        for m, view in enumerate(self.views):
            # Adam with a cosine learning-rate schedule: the last epochs settle instead of wandering (with
            # scikit-learn's constant rate, networks differing only in their seed read the same validation
            # writers 97.4 to 97.9 %; with the schedule 97.7 to 98.2 %: data/README.md)
            self.coefs_.append(mlp_train(np.ascontiguousarray(Z[:, VIEWS[view]]), y, hidden=(self.hidden,),
                                         epochs=self.max_iter, batch=_BATCH, lr=1e-3,
                                         weight_decay=self.alpha / _BATCH, seed=self.random_state + m,
                                         sample_weight=sample_weight))
        self.classes_ = np.arange(10)
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "coefs_"):
            raise NotFittedError("DigitReader is not fitted: call fit(X, y) or DigitReader.load(path) first "
                                 f"(the shipped file is {DEFAULT_READER})")

    def predict_log_proba(self, X: ArrayLike) -> NDArray:
        """Log of the members' mean probability, shape (n, 10)."""
        self._check_fitted()
        Z = (self._check_X(X) - self.mean_) / self.scale_
        p = np.zeros((len(Z), 10))
        for view, (W1, b1, W2, b2) in zip(self.views, self.coefs_):
            h = np.maximum(Z[:, VIEWS[view]] @ W1 + b1, 0.0) @ W2 + b2
            e = np.exp(h - h.max(1, keepdims=True))
            p += e / e.sum(1, keepdims=True)
        return np.log(p / len(self.coefs_) + 1e-12)

    def predict_proba(self, X: ArrayLike) -> NDArray:
        """Members' mean probability, shape (n, 10)."""
        return np.exp(self.predict_log_proba(X))

    def predict(self, X: ArrayLike) -> NDArray:
        """Most probable digit, shape (n,)."""
        return self.predict_log_proba(X).argmax(1)

    def read(self, Y: ArrayLike, pen_down: ArrayLike) -> NDArray:
        """Probabilities of shape (10,) of one knowledge model (Y of shape (N, 2), pen_down of shape (N,)).

        Raises
        ------
        ValueError
            NaN/inf, wrong shapes, or too little ink (see :func:`ink_strokes`).
        """
        return self.predict_proba(reader_features(ink_strokes(np.asarray(Y), np.asarray(pen_down)))[None])[0]

    # -- the shipped file: float16 weights, no pickles ------------------------------------------
    def save(self, path: str | Path, *, picture_net: Any = None, **meta: ArrayLike) -> Path:
        """Write the fitted reader (and ``meta`` arrays, stored as ``meta_<name>``) to an ``.npz``; with
        ``picture_net`` (a fitted :class:`._cnn.PictureNet`, the combination's third member) its arrays too."""
        self._check_fitted()
        arrays = {"mean": self.mean_, "scale": self.scale_, "views": np.array(self.views),
                  "params": np.array([self.hidden, self.max_iter, self.random_state]),
                  "alpha": np.float64(self.alpha)}
        for m, layers in enumerate(self.coefs_):
            for i, a in enumerate(layers):
                arrays[f"net{m}_{i}"] = np.asarray(a, np.float16)
        arrays.update({f"meta_{k}": np.asarray(v) for k, v in meta.items()})
        if picture_net is not None:
            arrays.update(picture_net.arrays())
        path = Path(path)
        np.savez_compressed(path, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path = DEFAULT_READER) -> "DigitReader":
        """Read a file written by :meth:`save`; ``meta_`` holds its ``meta_*`` arrays, ``picture_net_`` the picture
        network stored with it (None if none is)."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(_ERR_FILE.format(path=path))
        with np.load(path, allow_pickle=False) as z:
            hidden, max_iter, seed = (int(v) for v in z["params"])
            views = tuple(str(v) for v in z["views"])
            rec = cls(hidden=hidden, views=views, alpha=float(z["alpha"]), max_iter=max_iter, random_state=seed)
            rec.mean_, rec.scale_ = z["mean"].astype(float), z["scale"].astype(float)
            rec.coefs_ = [[z[f"net{m}_{i}"].astype(np.float32) for i in range(4)] for m in range(len(views))]
            rec.meta_ = {k[5:]: z[k] for k in z.files if k.startswith("meta_")}
            rec.picture_net_ = PictureNet.from_arrays(z)
        rec.classes_ = np.arange(10)
        rec.path_ = str(path)
        return rec

    @property
    def training_writers(self) -> set[str]:
        """Writers whose digits the reader was trained on (a benchmark's test writers must not be among them)."""
        self._check_fitted()
        return set(np.asarray(getattr(self, "meta_", {}).get("writers", [])).astype(str).tolist())
