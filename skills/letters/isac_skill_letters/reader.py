"""The letter reader: which of the 52 letters a knowledge model's ink is, and how sure.

It reads the writing skill's description of ink (:func:`isac_handwriting.reading.reader_features`: the
path resampled by arc length with the direction of writing and pen-up flags, direction-of-writing maps on a
grid, gradient histograms of a small picture, aspect and stroke count), upright, as the arm calibration gives
the knowledge model. Two kinds of members, whose mistakes differ, are mixed:

* one-hidden-layer ReLU networks (scikit-learn's ``MLPClassifier``, each with its own seed);
* an RBF support vector machine (scikit-learn's ``SVC``, one against one) on the features standardised and
  reduced by PCA to ``svm_dims`` components, with Platt's pairwise probabilities: each pair's sigmoid fitted
  by scikit-learn's ``LogisticRegression`` on the pair's decisions out of ``svm_cv`` folds (``cross_val_predict``;
  with ``groups``, a group's letters in one fold), as libsvm fits them, rather than by ``SVC(probability=True)``,
  which scikit-learn 1.9 deprecates and 1.11 removes. Its suggested replacement,
  ``CalibratedClassifierCV(SVC(), method="sigmoid", ensemble=False)`` (a sigmoid per class on the
  one-against-rest votes), was measured on the same decisions: 0.4-0.6 points less on the validation writers'
  pen paths and a worse ranking of its confidence (docs/letters.md), so the pairs are kept. On the validation
  writers' pen paths the SVM reads 1-1.5 points more than the networks, and the mixture more still.

The file keeps their weights (no pickles) and the forward pass is numpy (the SVMs' pairwise probabilities are
coupled as libsvm couples them, Wu, Lin & Weng's second method, by the same quadratic problem solved directly:
scikit-learn has no public coupling but ``SVC(probability=True)``'s), so reading one demonstration takes a few
milliseconds.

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

__all__ = ["DEFAULT_LETTER_READER", "LETTER_SPACES", "LetterReader"]

DEFAULT_LETTER_READER = Path(__file__).resolve().parent / "data" / "letter_reader.npz"

#: the reader's own spaces a knowledge model can be placed in (:meth:`LetterReader.embed`)
LETTER_SPACES = ("hidden", "svm", "features")
_ERR_FILE = ("letter reader file {path} not found; build it with `python -m isac_skill_letters.build.reader "
             "--data ../shared/data` (docs/letters.md)")
_ERR_X = "LetterReader: expected features of shape (n, {want}), got shape {got}"

def _platt(dec: NDArray, t: NDArray) -> tuple[float, float]:
    """Platt's sigmoid P(t | d) = 1 / (1 + exp(A d + B)) of one pair of classes, on Platt's smoothed targets (as
    libsvm's ``sigmoid_train``: (n1 + 1) / (n1 + 2) for the pair's first class, 1 / (n0 + 2) for the other), fitted
    by scikit-learn's unpenalised ``LogisticRegression``: each decision once as either class, weighted by its
    target."""
    from sklearn.linear_model import LogisticRegression

    dec, t = np.asarray(dec, float), np.asarray(t, bool)
    n1 = int(t.sum())
    n0 = len(t) - n1
    T = np.where(t, (n1 + 1.0) / (n1 + 2.0), 1.0 / (n0 + 2.0))
    fit = LogisticRegression(C=np.inf).fit(np.r_[dec, dec][:, None], np.r_[np.ones(len(dec)), np.zeros(len(dec))],
                                           sample_weight=np.r_[T, 1.0 - T])
    return -float(fit.coef_[0, 0]), -float(fit.intercept_[0])


#: an SVM's arrays worked out from the others when it is fitted or read, never stored
_DERIVED = ("sv_sq",)


def _note_sv_norms(m: dict[str, NDArray]) -> None:
    # the squared norms of the support vectors, for the kernel: once, not on every read (47k of them in the
    # shipped reader, 12 ms a read, as long as the rest of a labelling)
    m["sv_sq"] = (m["sv"] ** 2).sum(1)


def _svm_proba(m: dict[str, NDArray], X: NDArray) -> NDArray:
    """An RBF SVM's class probabilities: one-against-one decisions, Platt's sigmoids, libsvm's coupling."""
    Z = (((X - m["mean"]) / m["scale"] - m["pca_mean"]) @ m["pca"].T).astype(np.float32)
    sv, coef, nsv = m["sv"], m["coef"], m["nsv"]
    K = np.exp(-np.float32(m["gamma"]) * np.maximum(
        (Z ** 2).sum(1)[:, None] - 2 * Z @ sv.T + m["sv_sq"][None], 0.0))
    k = len(nsv)
    start = np.r_[0, np.cumsum(nsv)]
    i, j = np.triu_indices(k, 1)  # libsvm's order of the pairs: (0,1), (0,2), ..., (1,2), ...
    # each class's support vectors weighted by every row of coefficients: (n, k, k - 1)
    B = np.stack([K[:, start[c]:start[c + 1]] @ coef[:, start[c]:start[c + 1]].T for c in range(k)], 1)
    # decision of pair (i, j): class i's support vectors weighted by row j-1, class j's by row i
    dec = (B[:, i, j - 1] + B[:, j, i]).astype(float) + m["intercept"]
    r = np.clip(1.0 / (1.0 + np.exp(np.clip(dec * m["probA"] + m["probB"], -30, 30))), 1e-7, 1 - 1e-7)
    R = np.zeros((len(X), k, k))
    R[:, i, j], R[:, j, i] = r, 1.0 - r  # R[:, a, b]: P(a | a or b)
    # min p'Qp subject to sum(p) = 1 (Wu, Lin & Weng's second method, libsvm's multiclass_probability)
    Rt = np.transpose(R, (0, 2, 1))
    Q = -Rt * R
    Q[:, np.arange(k), np.arange(k)] = (Rt ** 2).sum(2)
    A = np.zeros((len(X), k + 1, k + 1))
    A[:, :k, :k], A[:, :k, k], A[:, k, :k] = Q, 1.0, 1.0
    b = np.zeros((len(X), k + 1, 1))
    b[:, k] = 1.0
    p = np.clip(np.linalg.solve(A, b)[:, :k, 0], 0.0, None)
    return p / p.sum(1, keepdims=True)


class LetterReader(ClassifierMixin, BaseEstimator):
    """A mixture of small ReLU networks and an RBF SVM on standardised ink features.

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
    svm_dims : int, default 100
        PCA components the SVM reads (its kernel's width is the components' total variance).
    svm_C : float, default 10.0
        The SVM's penalty; 0: no SVM, networks only.
    svm_cv : int, default 3
        Folds whose out-of-fold decisions fit the SVM's pairwise sigmoids (each fold one more SVM fit, on the
        rest).
    svm_weight : float, default 0.7
        The SVM's share of the mixed probabilities (the networks have the rest; chosen on the validation
        writers, ``build_reader``).
    networks : str or None, default None
        A reader file whose networks (and their standardisation) are taken instead of training new ones; the
        caller vouches that they were trained on the same writers (``build_reader`` checks it).
    random_state : int, default 0
    temperature : float, default 1.0
        Divides the log-probabilities before they are normalised again (fitted by ``build_reader``).
    threshold : float, default 0.5
        A reading less confident than this is no reading: the skill asks a person.
    """

    _parameter_constraints = {"hidden": (1, 4096), "n_members": (0, 16), "alpha": (0.0, 10.0),
                              "max_iter": (1, 10_000), "svm_dims": (2, 4096), "svm_C": (0.0, 1e4), "svm_cv": (2, 20),
                              "svm_weight": (0.0, 1.0), "temperature": (1e-3, 100.0), "threshold": (0.0, 1.0)}

    def __init__(self, *, hidden: int = 384, n_members: int = 2, alpha: float = 1e-2, max_iter: int = 40,
                 svm_dims: int = 100, svm_C: float = 10.0, svm_cv: int = 3,
                 svm_weight: float = 0.7, networks: str | None = None, random_state: int = 0,
                 temperature: float = 1.0, threshold: float = 0.5) -> None:
        self.hidden = hidden
        self.n_members = n_members
        self.alpha = alpha
        self.max_iter = max_iter
        self.svm_dims = svm_dims
        self.svm_C = svm_C
        self.svm_cv = svm_cv
        self.svm_weight = svm_weight
        self.networks = networks
        self.random_state = random_state
        self.temperature = temperature
        self.threshold = threshold

    def _validate(self) -> None:
        for name, (lo, hi) in self._parameter_constraints.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
                raise ValueError(f"LetterReader parameter {name}: expected a number in [{lo}, {hi}], got {v!r}")
        if self.n_members == 0 and not self.networks and not self.svm_C:
            raise ValueError("LetterReader: no members (n_members 0, no networks file and svm_C 0)")

    def fit(self, X: ArrayLike, y: ArrayLike, groups: ArrayLike | None = None) -> "LetterReader":
        """Fit on features of shape (n, n_features) and letters of shape (n,); ``groups`` (n,), e.g. writers,
        keeps each group's letters in one fold when the SVM's sigmoids are fitted (a letter's jittered copies
        and its writer's other letters would make its out-of-fold decisions look surer than a new writer's)."""
        import warnings

        from sklearn.decomposition import PCA
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPClassifier
        from sklearn.svm import SVC

        self._validate()
        X = np.asarray(X, float)
        y = np.asarray(y).astype(str)
        if X.ndim != 2 or len(X) != len(y):
            raise ValueError(f"LetterReader.fit: expected X (n, d) and y (n,), got {X.shape} and {y.shape}")
        self.classes_ = np.unique(y)
        if self.networks:
            other = LetterReader.load(self.networks)
            if list(other.classes_) != list(self.classes_) or len(other.mean_) != X.shape[1]:
                raise ValueError(f"LetterReader: the networks of {self.networks} read other letters")
            self.mean_, self.scale_, self.layers_ = other.mean_, other.scale_, other.layers_
        else:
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
        self.svms_ = []
        if self.svm_C > 0:
            mean, scale = X.mean(0), X.std(0) + 1e-6
            pca = PCA(min(self.svm_dims, X.shape[1]), random_state=self.random_state).fit((X - mean) / scale)
            Z = pca.transform((X - mean) / scale)
            gamma = 1.0 / float(Z.var(0).sum())
            svc = SVC(C=self.svm_C, gamma=gamma).fit(Z, y)
            probA, probB = self._pair_sigmoids(Z, y, groups, gamma)
            if list(svc.classes_) != list(self.classes_):
                raise RuntimeError("LetterReader.fit: the SVM saw other classes than the data holds")
            self.svms_.append({"mean": mean, "scale": scale, "pca": pca.components_,
                               "pca_mean": pca.mean_, "sv": svc.support_vectors_, "coef": svc.dual_coef_,
                               "intercept": svc.intercept_, "nsv": svc.n_support_, "probA": probA,
                               "probB": probB, "gamma": np.array(gamma)})
            _note_sv_norms(self.svms_[-1])
        self.n_features_in_ = X.shape[1]
        return self

    def _pair_sigmoids(self, Z: NDArray, y: NDArray, groups: ArrayLike | None, gamma: float) -> tuple[NDArray, NDArray]:
        """Platt's sigmoid of each pair of classes, on the pair's decisions out of ``svm_cv`` folds (scikit-learn's
        ``cross_val_predict``; libsvm's own procedure, which ``SVC(probability=True)`` ran with five random
        folds)."""
        from sklearn.model_selection import GroupKFold, StratifiedKFold, cross_val_predict
        from sklearn.svm import SVC

        k = len(self.classes_)
        y_idx = np.searchsorted(self.classes_, y)
        if groups is not None:
            groups = np.asarray(groups)
            if len(groups) != len(y):
                raise ValueError(f"LetterReader.fit: groups of shape {groups.shape} for {len(y)} letters")
            folds = list(GroupKFold(self.svm_cv).split(Z, y, groups))
        else:
            folds = list(StratifiedKFold(self.svm_cv, shuffle=True, random_state=self.random_state).split(Z, y))
        if any(len(np.unique(y[train])) != k for train, _ in folds):
            raise ValueError("LetterReader.fit: a fold of the SVM's sigmoids lacks a letter; give more letters of "
                             "each, or fewer svm_cv folds")
        D = cross_val_predict(SVC(C=self.svm_C, gamma=gamma, decision_function_shape="ovo"), Z, y, cv=folds,
                              method="decision_function")
        i, j = np.triu_indices(k, 1)
        fits = [_platt(D[m, p], y_idx[m] == a) for p, (a, b) in enumerate(zip(i, j))
                for m in [(y_idx == a) | (y_idx == b)]]
        return np.array([f[0] for f in fits]), np.array([f[1] for f in fits])

    def member_proba(self, X: ArrayLike) -> tuple[NDArray, NDArray]:
        """The networks' mean probabilities and the SVM's (zeros where there are none), each (n, n_classes)."""
        if not hasattr(self, "layers_"):
            raise NotFittedError("LetterReader is not fitted: call fit(X, y) or LetterReader.load(path)")
        X = np.asarray(X, float)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            raise ValueError(_ERR_X.format(want=self.n_features_in_, got=X.shape))
        Z = (X - self.mean_) / self.scale_
        nets = np.zeros((len(X), len(self.classes_)))
        for W1, b1, W2, b2 in self.layers_:
            logits = np.maximum(Z @ W1 + b1, 0.0) @ W2 + b2
            logits -= logits.max(1, keepdims=True)
            nets += np.exp(logits) / np.exp(logits).sum(1, keepdims=True) / len(self.layers_)
        svms = np.zeros_like(nets)
        for m in self.svms_:
            svms += _svm_proba(m, X) / len(self.svms_)
        return nets, svms

    def embed(self, x: ArrayLike, *, space: str = "hidden") -> NDArray:
        """Where one letter's features (shape (n_features,)) lie in the reader's own space: array of shape (n,), of
        unit length (what reading with memory places a person's models in, issue 28).

        ``space``: ``"hidden"`` (the default) the hidden layers of its networks, each of unit length, concatenated
        (n = hidden x networks); ``"svm"`` the PCA components the SVM reads (n = svm_dims); ``"features"`` the
        standardised features (n = n_features)."""
        if not hasattr(self, "layers_"):
            raise NotFittedError("LetterReader is not fitted: call fit(X, y) or LetterReader.load(path)")
        x = np.asarray(x, float)
        if x.shape != (self.n_features_in_,):
            raise ValueError(f"LetterReader.embed: expected the features of one letter, shape "
                             f"({self.n_features_in_},), got shape {x.shape}")
        Z = (x - self.mean_) / self.scale_
        if space == "features":
            v = Z
        elif space == "hidden" and self.layers_:
            hs = [np.maximum(Z @ W1 + b1, 0.0) for W1, b1, _, _ in self.layers_]
            v = np.concatenate([h / (np.linalg.norm(h) + 1e-9) for h in hs])
        elif space == "svm" and self.svms_:
            m = self.svms_[0]
            v = ((x - m["mean"]) / m["scale"] - m["pca_mean"]) @ m["pca"].T
        else:
            raise ValueError(f"LetterReader.embed space: expected one of {sorted(LETTER_SPACES)} (of members it has), "
                             f"got {space!r}")
        return v / (np.linalg.norm(v) + 1e-9)

    def _scores(self, X: ArrayLike) -> NDArray:
        nets, svms = self.member_proba(X)
        w = self.svm_weight if self.svms_ and self.layers_ else (1.0 if self.svms_ else 0.0)
        return np.log((1.0 - w) * nets + w * svms + 1e-12)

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
        """Write the fitted reader (and ``meta`` arrays, as ``meta_<name>``) to an ``.npz``: float16 network
        weights, support vectors and their coefficients (a probability moves by less than 1e-3), the rest
        float32."""
        if not hasattr(self, "layers_"):
            raise NotFittedError("LetterReader.save: fit it first")
        weights = {f"member{m}_{i}": np.asarray(a, np.float16) for m, layer in enumerate(self.layers_)
                   for i, a in enumerate(layer)}
        svms = {f"svm{k}_{name}": (np.asarray(a, np.float16) if name in ("sv", "coef") else
                                   a if a.dtype.kind in "iU" else np.asarray(a, np.float32))
                for k, m in enumerate(self.svms_) for name, a in m.items() if name not in _DERIVED}
        np.savez_compressed(Path(path), params=np.array(json.dumps(self.get_params())), classes=self.classes_,
                            mean=self.mean_, scale=self.scale_, n_networks=np.array(len(self.layers_)),
                            n_svms=np.array(len(self.svms_)), **weights, **svms,
                            **{f"meta_{k}": np.asarray(v) for k, v in meta.items()})
        return Path(path)

    @classmethod
    def load(cls, path: str | Path = DEFAULT_LETTER_READER) -> "LetterReader":
        """Read a file :meth:`save` wrote; its ``meta_*`` arrays are in ``meta_``."""
        if not Path(path).exists():
            raise FileNotFoundError(_ERR_FILE.format(path=path))
        with np.load(Path(path), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        params = json.loads(str(arrays.pop("params")))
        reader = cls(**{"svm_C": 0.0, **params})  # a file of networks only has no svm_C
        reader.classes_ = arrays.pop("classes").astype(str)
        reader.mean_, reader.scale_ = arrays.pop("mean").astype(float), arrays.pop("scale").astype(float)
        n_nets = int(arrays.pop("n_networks", reader.n_members))
        reader.layers_ = [tuple(arrays[f"member{m}_{i}"].astype(np.float32) for i in range(4)) for m in range(n_nets)]
        reader.svms_ = []
        for k in range(int(arrays.pop("n_svms", 0))):
            pre = f"svm{k}_"
            m = {name[len(pre):]: a for name, a in arrays.items() if name.startswith(pre)}
            reader.svms_.append({name: (a if a.dtype.kind in "iU" else a.astype(np.float32 if name in ("sv", "coef") else float))
                                 for name, a in m.items()})
            _note_sv_norms(reader.svms_[-1])
        reader.meta_ = {k[5:]: v for k, v in arrays.items() if k.startswith("meta_")}
        reader.n_features_in_ = len(reader.mean_)
        reader.path_ = str(path)
        return reader

    @property
    def training_writers(self) -> set[str]:
        """Writers whose letters it was trained or calibrated on (a benchmark's writers must not be among them)."""
        return set(np.asarray(getattr(self, "meta_", {}).get("writers", [])).astype(str).tolist())
