"""The digit reader: a mean of small networks (scikit-learn's ``MLPClassifier``) on the reader features of the ink
(:func:`isac_handwriting.reading.reader_features`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.exceptions import NotFittedError

from isac_handwriting.reading import N_READER_FEATURES, VIEWS, PictureNet, check_ranges, ink_strokes, reader_features

from ._mlp import fit_mlp, hidden_activations, mlp_arrays, mlp_from_arrays

__all__ = ["DEFAULT_READER", "DigitReader"]

DEFAULT_READER = Path(__file__).resolve().parent.parent / "data" / "digit_reader.npz"
_BATCH = 200  # training mini-batch (alpha is per batch, as scikit-learn's MLPClassifier counts it)
_ERR_FILE = ("digit reader file {path} not found; rebuild it with `OPENBLAS_NUM_THREADS=1 python -m "
             "isac_skill_writing.build.reader --data <the shared unipen-1a-dev.jsonl.gz>`")
_ERR_FEATURES = "DigitReader: expected features of shape (n, {want}), got shape {got}"
_ERR_PARAM = "DigitReader parameter {name}: expected {want}, got {got!r}"


class DigitReader(ClassifierMixin, BaseEstimator):
    """A mean of small ReLU networks (:class:`~sklearn.neural_network.MLPClassifier`, ``networks_``) on
    :func:`reader_features`, standardised.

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
        # Adam with a cosine learning-rate schedule: the last epochs settle instead of wandering (with
        # scikit-learn's constant rate, networks differing only in their seed read the same validation
        # writers 97.4 to 97.9 %; with the schedule 97.7 to 98.2 %: data/README.md)
        self.networks_ = [fit_mlp(np.ascontiguousarray(Z[:, VIEWS[view]]), y, hidden=(self.hidden,),
                                  max_iter=self.max_iter, batch_size=_BATCH, learning_rate=1e-3, alpha=self.alpha,
                                  random_state=self.random_state + m, sample_weight=sample_weight)
                          for m, view in enumerate(self.views)]
        self.classes_ = np.arange(10)
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "networks_"):
            raise NotFittedError("DigitReader is not fitted: call fit(X, y) or DigitReader.load(path) first "
                                 f"(the shipped file is {DEFAULT_READER})")

    def predict_log_proba(self, X: ArrayLike) -> NDArray:
        """Log of the members' mean probability, shape (n, 10)."""
        self._check_fitted()
        Z = (self._check_X(X) - self.mean_) / self.scale_
        p = sum(net.predict_proba(Z[:, VIEWS[view]]) for view, net in zip(self.views, self.networks_))
        return np.log(p / len(self.networks_) + 1e-12)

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

    def embed(self, Y: ArrayLike, pen_down: ArrayLike, *, space: str = "hidden") -> NDArray:
        """Where one knowledge model (``Y`` (N, 2), ``pen_down`` (N,)) lies in the reader's own space: array of shape
        (n,), of unit length.

        ``space``: ``"hidden"`` (the default) the hidden layers of its networks, each of unit length,
        concatenated (what the networks learned to tell the classes apart by; n = hidden x networks);
        ``"features"`` the standardised reader features (n = N_READER_FEATURES)."""
        self._check_fitted()
        Z = (reader_features(ink_strokes(np.asarray(Y), np.asarray(pen_down))) - self.mean_) / self.scale_
        if space == "features":
            return Z / (np.linalg.norm(Z) + 1e-9)
        if space != "hidden":
            raise ValueError(_ERR_PARAM.format(name="space", want="'hidden' or 'features'", got=space))
        hs = [hidden_activations(net, Z[VIEWS[view]])[0] for view, net in zip(self.views, self.networks_)]
        return np.concatenate([h / (np.linalg.norm(h) + 1e-9) for h in hs]) / np.sqrt(len(hs))

    # -- the shipped file: float16 weights, no pickles ------------------------------------------
    def save(self, path: str | Path, *, picture_net: Any = None, **meta: ArrayLike) -> Path:
        """Write the fitted reader (and ``meta`` arrays, stored as ``meta_<name>``) to an ``.npz``; with
        ``picture_net`` (a fitted :class:`~isac_handwriting.reading.PictureNet`, the combination's third member)
        its ONNX file beside it (``path`` with the suffix ``.onnx``) and its parameters in the ``.npz``."""
        self._check_fitted()
        arrays = {"mean": self.mean_, "scale": self.scale_, "views": np.array(self.views),
                  "params": np.array([self.hidden, self.max_iter, self.random_state]),
                  "alpha": np.float64(self.alpha)}
        for m, net in enumerate(self.networks_):
            for i, a in enumerate(mlp_arrays(net)):
                arrays[f"net{m}_{i}"] = np.asarray(a, np.float16)
        arrays.update({f"meta_{k}": np.asarray(v) for k, v in meta.items()})
        path = Path(path)
        if picture_net is not None:
            arrays.update(picture_net.save(path.with_suffix(".onnx")))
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
            rec.networks_ = [mlp_from_arrays([z[f"net{m}_{i}"] for i in range(4)]) for m in range(len(views))]
            rec.meta_ = {k[5:]: z[k] for k in z.files if k.startswith("meta_")}
            rec.picture_net_ = PictureNet.from_arrays(z, path.parent)
        rec.classes_ = np.arange(10)
        rec.path_ = str(path)
        return rec

    @property
    def training_writers(self) -> set[str]:
        """Writers whose digits the reader was trained on (a benchmark's test writers must not be among them)."""
        self._check_fitted()
        return set(np.asarray(getattr(self, "meta_", {}).get("writers", [])).astype(str).tolist())
