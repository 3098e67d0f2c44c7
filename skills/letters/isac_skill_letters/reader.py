"""The letter reader: which of the 52 letters a knowledge model's ink is, and how sure.

It reads the writing skill's description of ink (:func:`isac_skill_writing.recognition.reader_features`: the
path resampled by arc length with the direction of writing and pen-up flags, direction-of-writing maps on a
grid, gradient histograms of a small picture, aspect and stroke count), upright, as the arm calibration gives
the knowledge model. The classifier is a mean of one-hidden-layer ReLU networks (scikit-learn's
``MLPClassifier``), each with its own seed; the file keeps their weights as float16 (no pickles) and the forward
pass is numpy, so reading one demonstration takes a few milliseconds.

Its probabilities are sharpened or softened by a temperature fitted by likelihood on writers it was not trained
on (``build_reader``), so that a confidence means what it says; under :attr:`LetterReader.threshold` the skill
leaves a demonstration unlabelled and asks.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.exceptions import NotFittedError

__all__ = ["DEFAULT_LETTER_READER", "LetterReader"]

DEFAULT_LETTER_READER = Path(__file__).resolve().parent / "data" / "letter_reader.npz"

_ERR_FILE = ("letter reader file {path} not found; build it with `python -m isac_skill_letters.build_reader "
             "--data ../shared/data` (docs/letters.md)")
_ERR_X = "LetterReader: expected features of shape (n, {want}), got shape {got}"


class LetterReader(ClassifierMixin, BaseEstimator):
    """A mean of small ReLU networks on standardised ink features.

    Parameters
    ----------
    hidden : int, default 384
        Units of each network's hidden layer.
    n_members : int, default 2
        Networks averaged (seeds ``random_state``, ``random_state + 1``, ...).
    alpha : float, default 1e-2
        L2 penalty of each network.
    max_iter : int, default 40
        Adam epochs of each network (a fixed budget: the last epochs barely move the validation figures).
    random_state : int, default 0
    temperature : float, default 1.0
        Divides the log-probabilities before they are normalised again (fitted by ``build_reader``).
    threshold : float, default 0.5
        A reading less confident than this is no reading: the skill asks a person.
    """

    _parameter_constraints = {"hidden": (1, 4096), "n_members": (1, 16), "alpha": (0.0, 10.0),
                              "max_iter": (1, 10_000), "temperature": (1e-3, 100.0), "threshold": (0.0, 1.0)}

    def __init__(self, *, hidden: int = 384, n_members: int = 2, alpha: float = 1e-2, max_iter: int = 40,
                 random_state: int = 0, temperature: float = 1.0, threshold: float = 0.5) -> None:
        self.hidden = hidden
        self.n_members = n_members
        self.alpha = alpha
        self.max_iter = max_iter
        self.random_state = random_state
        self.temperature = temperature
        self.threshold = threshold

    def _validate(self) -> None:
        for name, (lo, hi) in self._parameter_constraints.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
                raise ValueError(f"LetterReader parameter {name}: expected a number in [{lo}, {hi}], got {v!r}")

    def fit(self, X: ArrayLike, y: ArrayLike) -> "LetterReader":
        """Fit on features of shape (n, n_features) and letters of shape (n,)."""
        import warnings

        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPClassifier

        self._validate()
        X = np.asarray(X, float)
        y = np.asarray(y).astype(str)
        if X.ndim != 2 or len(X) != len(y):
            raise ValueError(f"LetterReader.fit: expected X (n, d) and y (n,), got {X.shape} and {y.shape}")
        self.classes_ = np.unique(y)
        self.mean_, self.scale_ = X.mean(0), X.std(0) + 1e-6
        Z = (X - self.mean_) / self.scale_
        self.layers_ = []
        for m in range(self.n_members):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                net = MLPClassifier((self.hidden,), alpha=self.alpha, max_iter=self.max_iter,
                                    random_state=self.random_state + m).fit(Z, y)
            if list(net.classes_) != list(self.classes_):
                raise RuntimeError("LetterReader.fit: a member saw other classes than the data holds")
            self.layers_.append((net.coefs_[0], net.intercepts_[0], net.coefs_[1], net.intercepts_[1]))
        self.n_features_in_ = X.shape[1]
        return self

    def _scores(self, X: ArrayLike) -> NDArray:
        if not hasattr(self, "layers_"):
            raise NotFittedError("LetterReader is not fitted: call fit(X, y) or LetterReader.load(path)")
        X = np.asarray(X, float)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            raise ValueError(_ERR_X.format(want=self.n_features_in_, got=X.shape))
        Z = (X - self.mean_) / self.scale_
        mean_p = 0.0
        for W1, b1, W2, b2 in self.layers_:
            logits = np.maximum(Z @ W1 + b1, 0.0) @ W2 + b2
            logits -= logits.max(1, keepdims=True)
            mean_p = mean_p + np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
        return np.log(mean_p / len(self.layers_) + 1e-12)

    def predict_log_proba(self, X: ArrayLike, *, temperature: float | None = None) -> NDArray:
        """Calibrated log-probabilities of shape (n, n_classes)."""
        T = self.temperature if temperature is None else float(temperature)
        s = self._scores(X) / T
        s -= s.max(1, keepdims=True)
        return s - np.log(np.exp(s).sum(1, keepdims=True))

    def predict_proba(self, X: ArrayLike) -> NDArray:
        return np.exp(self.predict_log_proba(X))

    def predict(self, X: ArrayLike) -> NDArray:
        return self.classes_[self._scores(X).argmax(1)]

    # -- the shipped file --------------------------------------------------------------------------
    def save(self, path: str | Path, **meta: ArrayLike) -> Path:
        """Write the fitted reader (and ``meta`` arrays, as ``meta_<name>``) to an ``.npz``, float16 weights."""
        if not hasattr(self, "layers_"):
            raise NotFittedError("LetterReader.save: fit it first")
        weights = {f"member{m}_{i}": np.asarray(a, np.float16) for m, layer in enumerate(self.layers_)
                   for i, a in enumerate(layer)}
        np.savez_compressed(Path(path), params=np.array(json.dumps(self.get_params())), classes=self.classes_,
                            mean=self.mean_, scale=self.scale_, **weights,
                            **{f"meta_{k}": np.asarray(v) for k, v in meta.items()})
        return Path(path)

    @classmethod
    def load(cls, path: str | Path = DEFAULT_LETTER_READER) -> "LetterReader":
        """Read a file :meth:`save` wrote; its ``meta_*`` arrays are in ``meta_``."""
        if not Path(path).exists():
            raise FileNotFoundError(_ERR_FILE.format(path=path))
        with np.load(Path(path), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        reader = cls(**json.loads(str(arrays.pop("params"))))
        reader.classes_ = arrays.pop("classes").astype(str)
        reader.mean_, reader.scale_ = arrays.pop("mean").astype(float), arrays.pop("scale").astype(float)
        reader.layers_ = [tuple(arrays[f"member{m}_{i}"].astype(np.float32) for i in range(4))
                          for m in range(reader.n_members)]
        reader.meta_ = {k[5:]: v for k, v in arrays.items() if k.startswith("meta_")}
        reader.n_features_in_, reader.path_ = len(reader.mean_), str(path)
        return reader

    @property
    def training_writers(self) -> set[str]:
        """Writers whose letters it was trained or calibrated on (a benchmark's writers must not be among them)."""
        return set(np.asarray(getattr(self, "meta_", {}).get("writers", [])).astype(str).tolist())
