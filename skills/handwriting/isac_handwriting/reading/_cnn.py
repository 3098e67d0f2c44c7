"""A small convolutional network on the picture of the ink, in numpy: a reader of another kind.

The digit reader sees engineered descriptions (the resampled path, direction maps, gradient histograms); the
templates match paths (an elastic matcher, DTW against other writers' models, was tried and made the same
mistakes as they do). This one learns its own local features from pixels, as readers
of the page do: the 28 x 28 picture of the knowledge model's ink (the digit reader's picture, no order of
writing at all), two 'valid' convolutions (5 x 5, 16 maps; 3 x 3, 32 maps), each followed by ReLU and a 2 x 2
max-pool, a hidden layer of 128 ReLU units and a softmax. Trained by Adam with a cosine learning-rate schedule
(as the digit reader's networks), each picture's loss weighed; the forward pass of one picture is about a
million multiply-adds (a millisecond).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.exceptions import NotFittedError

from ._ink import ink_strokes, normalise_strokes
from ._params import check_ranges

__all__ = ["PictureNet", "ink_picture"]

SIDE, _BOX = 28, 22  # the picture: 28 x 28 px, the ink's larger side 22 px
_ERR_PARAM = "PictureNet parameter {name}: expected {want}, got {got!r}"
_ERR_X = "PictureNet: expected finite pictures of shape (n, 28, 28), got shape {got}"


def _shapes(hidden: int) -> list[tuple[int, ...]]:
    # conv 5x5 1->16 (28 -> 24, pool 12), conv 3x3 16->32 (12 -> 10, pool 5), dense 800 -> hidden -> 10
    return [(25, 16), (16,), (144, 32), (32,), (800, hidden), (hidden,), (hidden, 10), (10,)]


def _picture(strokes: list[NDArray]) -> NDArray:
    # the picture both readers see: this network's input, the digit reader's gradient histograms (here, not in
    # the digit reader, which imports this module for the network stored in its file)
    up = 4  # drawn 4x larger with anti-aliasing, then averaged down: a thin pen stays visible
    img = np.zeros((SIDE * up, SIDE * up), np.uint8)
    for st in normalise_strokes(strokes):
        p = np.stack([st[:, 0] * _BOX * up + SIDE * up / 2, -st[:, 1] * _BOX * up + SIDE * up / 2], 1)
        cv2.polylines(img, [np.round(p * 4).astype(np.int32).reshape(-1, 1, 2)], False, 255, 2 * up,
                      cv2.LINE_AA, shift=2)
    return cv2.resize(img, (SIDE, SIDE), interpolation=cv2.INTER_AREA).astype(float) / 255.0


def ink_picture(strokes: list[ArrayLike]) -> NDArray:
    """The 28 x 28 picture of upright ink (the digit reader's: larger side 22 px, anti-aliased, in [0, 1])."""
    return _picture([np.asarray(s, float).reshape(-1, 2) for s in strokes if len(s)]).astype(np.float32)


def _pool(h: NDArray) -> tuple[NDArray, NDArray]:
    B, H, W, C = h.shape
    r = h.reshape(B, H // 2, 2, W // 2, 2, C)
    return r.max((2, 4)), r


def _unpool(g: NDArray, p: NDArray, r: NDArray) -> NDArray:
    # the gradient goes to the maximum of each 2 x 2 window (to every tied one: ties are measure-zero)
    B, h, w, C = p.shape
    return ((r == p[:, :, None, :, None, :]) * g[:, :, None, :, None, :]).reshape(B, 2 * h, 2 * w, C)


def _forward(P: list[NDArray], x: NDArray, keep: bool = False):
    W1, b1, W2, b2, W3, b3, W4, b4 = P
    B = len(x)
    c1 = sliding_window_view(x, (5, 5), axis=(1, 2)).reshape(B * 576, 25)
    h1 = np.maximum(c1 @ W1 + b1, 0).reshape(B, 24, 24, 16)
    p1, r1 = _pool(h1)
    c2 = np.ascontiguousarray(sliding_window_view(p1, (3, 3), axis=(1, 2)).transpose(0, 1, 2, 4, 5, 3))
    c2 = c2.reshape(B * 100, 144)
    h2 = np.maximum(c2 @ W2 + b2, 0).reshape(B, 10, 10, 32)
    p2, r2 = _pool(h2)
    f = p2.reshape(B, 800)
    h3 = np.maximum(f @ W3 + b3, 0)
    z = h3 @ W4 + b4
    return (z, (c1, h1, p1, r1, c2, h2, p2, r2, f, h3)) if keep else z


def _gradients(P: list[NDArray], x: NDArray, y: NDArray, sw: NDArray) -> list[NDArray]:
    W2, W3, W4 = P[2], P[4], P[6]
    z, (c1, h1, p1, r1, c2, h2, p2, r2, f, h3) = _forward(P, x, True)
    B = len(x)
    z = z - z.max(1, keepdims=True)
    g = np.exp(z)
    g /= g.sum(1, keepdims=True)
    g[np.arange(B), y] -= 1
    g *= sw[:, None] / B
    gW4, gb4 = h3.T @ g, g.sum(0)
    g = (g @ W4.T) * (h3 > 0)
    gW3, gb3 = f.T @ g, g.sum(0)
    g = _unpool((g @ W3.T).reshape(B, 5, 5, 32), p2, r2) * (h2 > 0)
    g = g.reshape(B * 100, 32)
    gW2, gb2 = c2.T @ g, g.sum(0)
    gc = (g @ W2.T).reshape(B, 10, 10, 3, 3, 16)
    gp1 = np.zeros((B, 12, 12, 16), np.float32)
    for i in range(3):
        for j in range(3):
            gp1[:, i:i + 10, j:j + 10] += gc[:, :, :, i, j]
    g = (_unpool(gp1, p1, r1) * (h1 > 0)).reshape(B * 576, 16)
    return [c1.T @ g, g.sum(0), gW2, gb2, gW3, gb3, gW4, gb4]


class PictureNet(ClassifierMixin, BaseEstimator):
    """A small convolutional network on 28 x 28 pictures of ink (:func:`ink_picture`).

    Parameters
    ----------
    hidden : int
        Units of the hidden dense layer.
    max_iter : int
        Adam epochs (the learning rate falls from ``learning_rate`` to 0 along a cosine).
    learning_rate : float
    alpha : float
        L2 penalty on the weights (per step, added to the gradient).
    batch_size : int
    random_state : int
    """

    _parameter_constraints = {"hidden": (int, 1, 4096), "max_iter": (int, 1, 1000), "learning_rate": (float, 1e-6, 1.0),
                              "alpha": (float, 0.0, 1.0), "batch_size": (int, 1, 100_000)}

    def __init__(self, *, hidden: int = 128, max_iter: int = 8, learning_rate: float = 1e-3, alpha: float = 1e-4,
                 batch_size: int = 128, random_state: int = 0) -> None:
        self.hidden = hidden
        self.max_iter = max_iter
        self.learning_rate = learning_rate
        self.alpha = alpha
        self.batch_size = batch_size
        self.random_state = random_state

    def _check_params(self) -> None:
        check_ranges(self, _ERR_PARAM)

    @staticmethod
    def _check_X(X: ArrayLike) -> NDArray:
        X = np.asarray(X, np.float32)
        if X.ndim != 3 or X.shape[1:] != (SIDE, SIDE) or not np.all(np.isfinite(X)):
            raise ValueError(_ERR_X.format(got=X.shape))
        return X

    def fit(self, X: ArrayLike, y: ArrayLike, sample_weight: ArrayLike | None = None, *, log=None) -> "PictureNet":
        """Fit on pictures (n, 28, 28) and digits 0-9 (n,); ``sample_weight`` (n,) weighs each one's loss."""
        self._check_params()
        X = self._check_X(X)
        y = np.asarray(y).astype(int)
        if y.shape != (len(X),) or set(np.unique(y)) != set(range(10)):
            raise ValueError(f"PictureNet.fit: expected one digit per picture and every digit 0-9 among them; got "
                             f"{len(y)} labels for {len(X)} pictures")
        sw = np.ones(len(X)) if sample_weight is None else np.asarray(sample_weight, float)
        if sw.shape != y.shape or not np.all(np.isfinite(sw)) or np.any(sw < 0) or not sw.sum() > 0:
            raise ValueError(f"PictureNet.fit: expected finite non-negative sample weights of shape {y.shape}, not "
                             f"all 0")
        sw = (sw / sw.mean()).astype(np.float32)
        rng = np.random.default_rng(self.random_state)
        P = [(rng.normal(0, np.sqrt(2.0 / s[0]), s) if len(s) == 2 else np.zeros(s)).astype(np.float32)
             for s in _shapes(self.hidden)]
        m = [np.zeros_like(p) for p in P]
        v = [np.zeros_like(p) for p in P]
        step = 0
        for ep in range(self.max_iter):
            lr = self.learning_rate * 0.5 * (1 + np.cos(np.pi * ep / self.max_iter))
            order = rng.permutation(len(X))
            for s in range(0, len(X), self.batch_size):
                idx = order[s:s + self.batch_size]
                step += 1
                for i, g in enumerate(_gradients(P, X[idx], y[idx], sw[idx])):
                    if i % 2 == 0:
                        g = g + self.alpha * P[i]
                    m[i] = 0.9 * m[i] + 0.1 * g
                    v[i] = 0.999 * v[i] + 0.001 * g * g
                    P[i] -= (lr * (m[i] / (1 - 0.9 ** step)) / (np.sqrt(v[i] / (1 - 0.999 ** step)) + 1e-8)
                             ).astype(np.float32)
            if log is not None:
                log(f"PictureNet epoch {ep + 1}/{self.max_iter}")
        self.coefs_ = P
        self.classes_ = np.arange(10)
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "coefs_"):
            raise NotFittedError("PictureNet is not fitted: call fit(X, y) or load it from the digit reader file")

    def predict_log_proba(self, X: ArrayLike) -> NDArray:
        """Log-probabilities of shape (n, 10)."""
        self._check_fitted()
        X = self._check_X(X)
        out = []
        for s in range(0, len(X), 512):
            z = _forward(self.coefs_, X[s:s + 512])
            z = z - z.max(1, keepdims=True)
            out.append(z - np.log(np.exp(z).sum(1, keepdims=True)))
        return np.concatenate(out) if out else np.zeros((0, 10))

    def predict_proba(self, X: ArrayLike) -> NDArray:
        """Probabilities of shape (n, 10)."""
        return np.exp(self.predict_log_proba(X))

    def embed(self, Y: ArrayLike, pen_down: ArrayLike) -> NDArray:
        """The hidden layer's activity (array of shape (hidden,)) for one knowledge model (``Y`` (N, 2), ``pen_down``
        (N,)): the network's own description of the picture, where pictures of one class lie together (a reader
        with memory finds a person's stored models near a new one there)."""
        self._check_fitted()
        x = ink_picture(ink_strokes(np.asarray(Y), np.asarray(pen_down)))[None]
        return _forward(self.coefs_, x, keep=True)[1][-1][0].astype(float)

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
        return self.predict_proba(ink_picture(ink_strokes(np.asarray(Y), np.asarray(pen_down)))[None])[0]

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.two_d_array = False  # pictures (n, 28, 28), not a table
        tags.input_tags.three_d_array = True
        return tags

    # -- stored beside the digit reader (``cnn_*`` arrays of its file), float16 weights ---------------------
    def arrays(self) -> dict[str, NDArray]:
        """The fitted state as named arrays (what :meth:`from_arrays` reads back)."""
        self._check_fitted()
        out = {f"cnn_{i}": np.asarray(p, np.float16) for i, p in enumerate(self.coefs_)}
        out["cnn_params"] = np.array([self.hidden, self.max_iter, self.batch_size, self.random_state])
        out["cnn_rates"] = np.array([self.learning_rate, self.alpha])
        return out

    @classmethod
    def from_arrays(cls, z) -> "PictureNet | None":
        """A PictureNet from :meth:`arrays`' arrays (a dict or an open ``.npz``); None if they are not there."""
        if "cnn_params" not in getattr(z, "files", z):
            return None
        hidden, max_iter, batch, seed = (int(v) for v in z["cnn_params"])
        lr, alpha = (float(v) for v in z["cnn_rates"])
        net = cls(hidden=hidden, max_iter=max_iter, learning_rate=lr, alpha=alpha, batch_size=batch,
                  random_state=seed)
        net.coefs_ = [np.asarray(z[f"cnn_{i}"], np.float32) for i in range(8)]
        net.classes_ = np.arange(10)
        return net
