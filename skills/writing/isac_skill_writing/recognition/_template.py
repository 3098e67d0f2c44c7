"""Beyond the paper: recognising the knowledge model by the order in which it was written.

OCR sees a picture; the knowledge model also says in which order its points were written.
Each model is resampled by arc length to a path of :data:`N_POINTS` points (pen-up jumps
flagged) described by position, direction of writing and pen state; it is compared in all 8
orientations of the dihedral group with templates (real digits of non-held-out writers, the
robot's prior knowledge of digits, cf. the paper's Figure 2) by dynamic time warping, which
absorbs the uneven speed of writing and the mild distortion of the embedding. Taking the
minimum over the 8 orientations makes the result invariant to them; stroke order and
direction survive every rotation and flip, which is what keeps a 6 from a half-turned 9 and a
2 from a flipped 5.

Per class, the distance of the best (orientation, template) pair becomes a probability by a
softmax whose temperature was fitted (maximum likelihood) on validation writers when the
template file was built; optionally a compact numpy MLP trained on distorted training
writers (input: the same feature path, averaged over the 8 orientations, hence invariant)
is multiplied in as a product of experts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.exceptions import NotFittedError

from isac_handwriting.reading import N_POINTS, check_ranges, dtw_distances, ink_strokes, orient_features, path_features

from ._mlp import mlp_from_arrays

__all__ = ["DEFAULT_TEMPLATES", "TemplateEvidence", "TemplateRecogniser", "NotFittedError"]

DEFAULT_TEMPLATES = Path(__file__).resolve().parent.parent / "data" / "digit_templates.npz"

_ERR_NOT_FITTED = ("TemplateRecogniser is not fitted: call fit(feats, labels, writers) or "
                   "load(path) first (the shipped file is {path})")
_ERR_PARAM = "TemplateRecogniser parameter {name}: expected {want}, got {got!r}"
_ERR_FIT = "TemplateRecogniser.fit: {what}"


@dataclass
class TemplateEvidence:
    """What the template recogniser made of one knowledge model.

    Attributes
    ----------
    proba : array of shape (10,)
        Calibrated class probabilities.
    label : str
        Most probable digit.
    confidence : float
        ``proba.max()``.
    class_distance : array of shape (10,)
        Best DTW distance per class over the 8 orientations and all templates.
    orientation_label : list of 8 str
        Class of the nearest template in each orientation (``D4`` order).
    orientation_distance : array of shape (8,)
        Distance of that nearest template (lock-step, or DTW if it was re-ranked).
    orientation : int
        Orientation (index into ``D4``) of the best match (prior included).
    nearest_writer : str
        Writer of the best-matching template.
    mlp_proba : array of shape (10,) or None
        The MLP expert's probabilities (prior-weighted over orientations).
    orientation_distances : array of shape (8, 10)
        Best distance per orientation and class.
    orientation_proba : array of shape (8,)
        Posterior over the orientations given the most probable class (prior included).
    """

    proba: np.ndarray
    label: str
    confidence: float
    class_distance: np.ndarray
    orientation_label: list[str]
    orientation_distance: np.ndarray
    orientation: int
    nearest_writer: str = ""
    mlp_proba: np.ndarray | None = field(default=None, repr=False)
    orientation_distances: np.ndarray | None = field(default=None, repr=False)
    orientation_proba: np.ndarray | None = field(default=None, repr=False)


class TemplateRecogniser(ClassifierMixin, BaseEstimator):
    """Nearest templates under dynamic time warping, invariant to the 8 orientations.

    Parameters
    ----------
    n_candidates : int
        (orientation, template) pairs kept by the fast lock-step distance for DTW re-ranking.
    band : int
        Sakoe-Chiba band half-width of the DTW, in points.
    weights : tuple of 5 floats
        Weights of x, y, cos, sin, pen-up in the squared local distance.
    temperature : float or None
        Softmax temperature on class distances; None: the one stored in the template file
        (fitted on validation writers), else 0.01.
    mlp_weight : float
        Exponent of the MLP's probabilities in the product of experts (0: templates only;
        on 400 validation-writer digits 0 / 0.3 / 0.6 / 1 gave 93.3 / 94.3 / 94.0 / 93.5 %, within
        noise; 1 is kept because the stored temperature and threshold were fitted with it).
    orientation_prior : array of shape (8,) or None
        Prior weight of each ``D4`` orientation of the query (normalised; every entry must be
        positive, so no orientation is ever ruled out). None: uniform, and the result is
        invariant to the 8 orientations. Knowledge models made through the arm are not in an
        arbitrary orientation (see ``arm_calibration``); the :class:`Recogniser` passes the
        prior measured on calibration demonstrations.

    A scikit-learn classifier (``get_params``, ``clone``) whose ``X`` is resampled feature paths of shape
    (n, N_POINTS, 5) (:func:`path_features`), not a 2-D table: ``fit(X, y, writers)`` keeps them as the
    templates; :meth:`recognise` reads one knowledge model.
    """

    _parameter_constraints = {
        "n_candidates": (int, 1, 100_000),
        "band": (int, 0, N_POINTS),
        "mlp_weight": (float, 0.0, 10.0),
    }

    def __init__(self, *, n_candidates: int = 96, band: int = 6,
                 weights: tuple[float, ...] = (1.0, 1.0, 0.15, 0.15, 0.3),
                 temperature: float | None = None, mlp_weight: float = 1.0,
                 orientation_prior: np.ndarray | None = None) -> None:
        self.n_candidates = n_candidates
        self.band = band
        self.weights = weights
        self.temperature = temperature
        self.mlp_weight = mlp_weight
        self.orientation_prior = orientation_prior

    def _check_params(self) -> None:
        check_ranges(self, _ERR_PARAM)
        if len(self.weights) != 5 or min(self.weights) < 0:
            raise ValueError(_ERR_PARAM.format(name="weights", want="5 non-negative floats",
                                               got=self.weights))

    # -- fitting / loading --------------------------------------------------------------------
    def fit(self, feats: np.ndarray, labels: np.ndarray, writers: np.ndarray, *,
            temperature: float | None = None, mlp_params: list[np.ndarray] | None = None
            ) -> "TemplateRecogniser":
        """Store templates.

        Parameters
        ----------
        feats : array of shape (n_templates, N_POINTS, 5)
            :func:`path_features` of upright training digits.
        labels : int array of shape (n_templates,)
        writers : str array of shape (n_templates,)
        temperature : float, optional
            Calibrated softmax temperature.
        mlp_params : list of arrays, optional
            Parameters of the invariant MLP expert.
        """
        self._check_params()
        feats = np.asarray(feats, np.float32)
        labels = np.asarray(labels).astype(int)
        if feats.ndim != 3 or feats.shape[1:] != (N_POINTS, 5):
            raise ValueError(_ERR_FIT.format(what=f"feats: expected shape (n, {N_POINTS}, 5), "
                                             f"got {feats.shape}"))
        if len(labels) != len(feats) or len(writers) != len(feats):
            raise ValueError(_ERR_FIT.format(what="feats, labels and writers differ in length"))
        if set(np.unique(labels)) - set(range(10)):
            raise ValueError(_ERR_FIT.format(what="labels: expected digits 0-9"))
        self.templates_ = feats
        self.labels_ = labels
        self.writers_ = np.asarray(writers).astype(str)
        t = self.temperature if self.temperature is not None else temperature
        self.temperature_ = float(t if t is not None else 0.01)
        self.mlp_params_ = mlp_params
        self._mlp = None
        w = np.sqrt(np.asarray(self.weights, np.float32))
        self._flat = (feats * w).reshape(len(feats), -1)
        self._flat_sq = (self._flat ** 2).sum(1)
        self.classes_ = np.arange(10)
        return self

    @classmethod
    def load(cls, path: str | Path = DEFAULT_TEMPLATES, **params) -> "TemplateRecogniser":
        """Load a template file written by ``build_templates``."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(
                f"template file {path} not found; rebuild it with `python -m "
                "isac_skill_writing.build.templates --data "
                "<the shared unipen-1a-dev.jsonl.gz> --out <path>`")
        z = np.load(path, allow_pickle=False)
        n_layers = int(z["mlp_layers"]) if "mlp_layers" in z else 0
        mlp = [z[f"mlp_{i}"].astype(np.float32) for i in range(2 * n_layers)] or None
        rec = cls(**params)
        rec.fit(z["feats"].astype(np.float32), z["labels"], z["writers"],
                temperature=float(z["temperature"]), mlp_params=mlp)
        rec.meta_ = {k: z[k] for k in z.files if k.startswith("meta_") or k in
                     ("tess_channel", "threshold", "held_out_rule")}
        rec.path_ = str(path)
        rec.classes_ = np.arange(10)
        return rec

    @property
    def template_writers(self) -> set[str]:
        """Writers whose digits are templates (for checking test writers are not among them)."""
        self._check_fitted()
        return set(self.writers_.tolist())

    def _check_fitted(self) -> None:
        if not hasattr(self, "templates_"):
            raise NotFittedError(_ERR_NOT_FITTED.format(path=DEFAULT_TEMPLATES))

    # -- recognition ----------------------------------------------------------------------------
    def features(self, Y: np.ndarray, pen_down: np.ndarray) -> np.ndarray:
        """Validated feature path of a knowledge model, shape (N_POINTS, 5)."""
        return path_features(ink_strokes(Y, pen_down)).astype(np.float32)

    def mlp_proba(self, q: np.ndarray) -> np.ndarray | None:
        """MLP probabilities, prior-weighted mean over the 8 orientations, shape (10,)."""
        if not self.mlp_params_:
            return None
        if getattr(self, "_mlp", None) is None:  # the stored layers as scikit-learn's estimator, made once
            self._mlp = mlp_from_arrays(self.mlp_params_)
        return self._prior() @ self._mlp.predict_proba(orient_features(q).reshape(8, -1))

    def _prior(self) -> np.ndarray:
        """Orientation prior of shape (8,), strictly positive, summing to 1 (uniform if None)."""
        if self.orientation_prior is None:
            return np.full(8, 1.0 / 8)
        pi = np.asarray(self.orientation_prior, float)
        if pi.shape != (8,) or not np.all(np.isfinite(pi)) or pi.min() <= 0:
            raise ValueError(_ERR_PARAM.format(
                name="orientation_prior", want="None or 8 positive finite weights (one per D4 "
                "orientation; a zero would make that orientation unrecognisable)", got=pi))
        return pi / pi.sum()

    def orientation_class_distances(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Best distance per (orientation, class) and the nearest template of each.

        Lock-step distances to every template in the 8 orientations pick the
        ``n_candidates`` (orientation, template) pairs with the smallest prior-penalised
        distance ``d - temperature * log(prior)``; those are re-ranked by DTW. A cell without
        a re-ranked pair keeps its best lock-step distance, an upper bound of its DTW distance
        (the diagonal path).

        Parameters
        ----------
        q : array of shape (N_POINTS, 5)

        Returns
        -------
        D : array of shape (8, 10)
            Distance of the best template of class c in orientation k (inf: no template).
        nearest : int array of shape (8, 10)
            Index of that template (-1: none).
        """
        self._check_fitted()
        w = np.asarray(self.weights, np.float32)
        qo = orient_features(q.astype(np.float32))  # (8, n, 5)
        qf = (qo * np.sqrt(w)).reshape(8, -1)
        # lock-step squared distances via |a|^2 + |b|^2 - 2ab, shape (8, n_templates)
        d = (qf ** 2).sum(1)[:, None] + self._flat_sq[None] - 2.0 * qf @ self._flat.T
        d = np.maximum(d, 0.0) / N_POINTS
        pen = -self.temperature_ * np.log(self._prior())
        n_c = min(self.n_candidates, d.size)
        flat = np.argpartition((d + pen[:, None]).ravel(), n_c - 1)[:n_c]
        ok, ti = np.unravel_index(flat, d.shape)
        dd = dtw_distances(qo[ok], self.templates_[ti], w, self.band)
        D = np.full((8, 10), np.inf)
        nearest = np.full((8, 10), -1, int)
        for c in range(10):
            idx = np.flatnonzero(self.labels_ == c)
            if len(idx):
                j = d[:, idx].argmin(1)
                D[:, c] = d[np.arange(8), idx[j]]
                nearest[:, c] = idx[j]
        d_re = d[ok, ti].copy()  # DTW replaces the lock-step distance where it is smaller
        for k, t, v in zip(ok, ti, np.minimum(dd, d_re)):
            c = self.labels_[t]
            if v < D[k, c]:
                D[k, c], nearest[k, c] = v, t
        return D, nearest

    def recognise_features(self, q: np.ndarray, *, orientation: int | None = None) -> TemplateEvidence:
        """Recognise a feature path of shape (N_POINTS, 5).

        The orientation is a hidden variable with prior ``pi_k`` (uniform when
        ``orientation_prior`` is None, which makes the result invariant to the 8
        orientations):

            p(c | q) ∝ sum_k pi_k exp(-D[k, c] / T)          (templates, softmax per orientation)
            p_mlp(c | q) = sum_k pi_k p_mlp(c | D4[k] q)     (MLP expert)

        and the two are multiplied (product of experts, MLP to the power ``mlp_weight``).

        ``orientation`` (index into ``D4``; 0: upright, as ink on the page is): the orientation
        is known, and the class is read in that orientation only, whatever the prior.
        """
        D, nearest = self.orientation_class_distances(q)
        pi = self._prior()
        T = self.temperature_
        # eq.: log sum_k pi_k exp(-D/T), stabilised; per class the orientation-marginal score
        lj = np.log(pi)[:, None] - D / T  # (8, 10) joint log-score of (orientation, class)
        if orientation is not None:
            if orientation not in range(8):
                raise ValueError(_ERR_PARAM.format(name="orientation", want="None or 0-7", got=orientation))
            lj = np.where(np.arange(8)[:, None] == orientation, lj, -np.inf)
        m = lj.max()
        lp = m + np.log(np.exp(lj - m).sum(0))
        pm = self.mlp_proba(q)
        if pm is not None and self.mlp_weight > 0:
            # product of experts: the two see the same path but err differently
            lp = lp + self.mlp_weight * np.log(pm + 1e-12)
        p = np.exp(lp - lp.max())
        p /= p.sum()
        # posterior over orientations given the most probable class
        c_best = int(p.argmax())
        lo = lj[:, c_best]
        po = np.exp(lo - lo.max())
        po /= po.sum()
        o_best = D.argmin(1)
        class_d = D.min(0)
        k_best = int(np.argmax(lj.max(1)))
        best = int(nearest[k_best, int(np.argmax(lj[k_best]))])
        return TemplateEvidence(
            proba=p, label=str(c_best), confidence=float(p.max()),
            class_distance=class_d, orientation_label=[str(int(v)) for v in o_best],
            orientation_distance=D[np.arange(8), o_best], orientation=k_best,
            nearest_writer=str(self.writers_[best]) if best >= 0 else "", mlp_proba=pm,
            orientation_distances=D, orientation_proba=po)

    def recognise(self, Y: np.ndarray, pen_down: np.ndarray, *, orientation: int | None = None) -> TemplateEvidence:
        """Recognise a knowledge model (Y of shape (N, 2), pen_down of shape (N,)).

        ``orientation``: see :meth:`recognise_features` (0 for ink known to be upright).
        """
        return self.recognise_features(self.features(Y, pen_down), orientation=orientation)

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Class probabilities of shape (n, 10) of feature paths ``X`` of shape (n, N_POINTS, 5)."""
        return np.array([self.recognise_features(q).proba for q in np.asarray(X, float)])

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Most probable digit (n,) of feature paths ``X`` of shape (n, N_POINTS, 5)."""
        return self.predict_proba(X).argmax(1)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.two_d_array = False  # feature paths (n, N_POINTS, 5), not a table
        tags.input_tags.three_d_array = True
        return tags
