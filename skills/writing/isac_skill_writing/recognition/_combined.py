"""The combined recogniser: the digit reader, the picture network, the templates and Tesseract, naive Bayes in
log space.

With the digit reader (the default, ``data/digit_reader.npz``, built by
``python -m isac_skill_writing.build.reader``):

    s(c) = w_r log p_reader(c | model) + w_t log p_template(c | model) + w_c log p_cnn(c | model)
    p(c | model) ∝ exp(s(c) / T)                                      (Tesseract not consulted)
    p(c | model) ∝ exp((s(c) + w_s log P(tesseract vote = t | c)) / T)  (consulted)

``p_cnn`` is the picture network's (:class:`._cnn.PictureNet`, stored in the reader file; ``w_c = 0`` in a file
without one). The weights ``w_r``, ``w_t`` and ``w_c`` (some of them may be 0: the combination may be one member alone where that
is the most accurate on the validation writers), the temperature ``T`` (maximum likelihood: the confidence is calibrated),
Tesseract's confusion channel ``P(t | c)`` (11 columns: digits and "no reading"), its weight ``w_s``, the
gate (Tesseract is consulted only when the confidence without it is below ``tess_gate``: it costs a
process start and is right about a third of the time alone) and the threshold are all fitted on
knowledge models made through the arm of writers the parts reading them never saw (writer-disjoint
folds); the build keeps a part only where it does not make the combination less accurate on those folds
than its best member. Below ``threshold`` the label is None: the skill stores the model unlabelled and
asks a person.

Without the reader (``reader=None``), the template recogniser's calibrated probability takes its place
(``w_t = 1``, ``T = 1``) with the arm calibration's channel, gate and threshold (``data/arm_calibration.npz``,
built by ``python -m isac_skill_writing.build.calibrate_arm``): the recogniser of the paper's
reproduction before the reader. Either way the knowledge model's orientation is not arbitrary through the
arm: the template recogniser weighs the 8 orientations by the prior measured on calibration
demonstrations, and :attr:`Recognition.tesseract_consulted` says whether Tesseract was run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

from isac_handwriting.reading import DEFAULT_CALIBRATION, fit_threshold, load_calibration

from ._digit_reader import DEFAULT_READER, DigitReader
from ._tesseract import TesseractReading, TesseractRecogniser
from ._template import DEFAULT_TEMPLATES, TemplateEvidence, TemplateRecogniser


__all__ = ["Recognition", "Recogniser", "fit_combination", "tess_channel_from_counts"]


def tess_channel_from_counts(counts: np.ndarray, prior: float = 1.0) -> np.ndarray:
    """P(vote | true digit) from counts of shape (10, 11) (column 10: no reading).

    Returns an array of shape (10, 11), rows summing to 1, with ``prior`` pseudo-counts.
    """
    c = np.asarray(counts, float) + prior
    return c / c.sum(1, keepdims=True)


def _log_softmax(s: np.ndarray) -> np.ndarray:
    s = s - s.max(1, keepdims=True)
    return s - np.log(np.exp(s).sum(1, keepdims=True))


def fit_combination(log_p_reader: np.ndarray, log_p_template: np.ndarray, y: np.ndarray, *,
                    log_p_cnn: np.ndarray | None = None, max_unlabelled: float = 0.01,
                    shares: int = 21) -> dict[str, float]:
    """The combination's weights, temperature and threshold, fitted on validation writers' models.

    ``s = w_r log p_reader + w_t log p_template (+ w_c log p_cnn)`` with the weights summing to 1 (the
    temperature sets the scale): the weights from a grid of steps ``1 / (shares - 1)`` on the simplex, which
    holds each member alone, chosen by accuracy (ties: likelihood), so the combination is never less accurate
    on these models than its best member; the temperature ``T`` of ``softmax(s / T)`` by maximum likelihood
    (the confidence is calibrated); the threshold leaving at most ``max_unlabelled`` of the models unlabelled
    (:func:`fit_threshold`).

    Parameters
    ----------
    log_p_reader, log_p_template : arrays of shape (n, 10)
        Each member's log-probabilities of models it was not fitted on.
    y : int array of shape (n,)
    log_p_cnn : array of shape (n, 10), optional
        The picture network's, likewise (None: two members, ``cnn_weight`` 0).

    Returns
    -------
    dict
        ``reader_weight``, ``template_weight``, ``cnn_weight``, ``temperature``, ``threshold``,
        ``accuracy`` (of the combination), ``accuracy_reader``, ``accuracy_template``, ``accuracy_cnn``
        (None without it).
    """
    lr, lt, y = np.asarray(log_p_reader, float), np.asarray(log_p_template, float), np.asarray(y, int)
    le = None if log_p_cnn is None else np.asarray(log_p_cnn, float)
    taus = np.geomspace(0.2, 5.0, 60)
    grid = np.linspace(0.0, 1.0, shares)
    best = None
    for a in grid:
        for e in (grid[grid <= 1.0 - a + 1e-9] if le is not None else [0.0]):
            w_r = max(0.0, 1.0 - a - e)
            s = w_r * lr + a * lt + (e * le if le is not None else 0.0)
            acc = (s.argmax(1) == y).mean()
            if best is not None and acc < best[0][0]:
                continue  # the temperature does not change the decision: only a tie needs its likelihood
            lls = [_log_softmax(s / t)[np.arange(len(y)), y].mean() for t in taus]
            T = float(taus[int(np.argmax(lls))])
            lp = _log_softmax(s / T)
            key = (acc, lp[np.arange(len(y)), y].mean())
            if best is None or key > best[0]:
                best = (key, w_r, a, float(e), T, lp)
    (acc, _), w_r, w_t, w_e, T, lp = best
    return {"reader_weight": float(w_r), "template_weight": float(w_t), "cnn_weight": w_e, "temperature": T,
            "threshold": fit_threshold(np.exp(lp), max_unlabelled), "accuracy": float(acc),
            "accuracy_reader": float((lr.argmax(1) == y).mean()),
            "accuracy_template": float((lt.argmax(1) == y).mean()),
            "accuracy_cnn": None if le is None else float((le.argmax(1) == y).mean())}


@dataclass
class Recognition:
    """The result of recognising one knowledge model.

    Attributes
    ----------
    label : str or None
        The digit, or None when ``confidence`` is below the threshold (ask a person).
    confidence : float
        Combined probability of the most probable digit, in [0, 1] (calibrated on validation writers).
    proba : array of shape (10,)
        Combined probabilities.
    best : str
        Most probable digit even when ``label`` is None.
    template_label, tesseract_label : str or None
        What each recogniser alone says.
    template : TemplateEvidence
        Per-orientation template evidence (labels, distances), class distances, proba.
    tesseract : TesseractReading or None
        Per-orientation Tesseract readings and its vote (None if Tesseract was not consulted).
    tesseract_consulted : bool
        Whether Tesseract was run (False: the others were confident enough, or it is off).
    seconds : float
        Wall time of this recognition.
    reader_label : str or None
        What the digit reader alone says (None without a reader).
    reader_proba : array of shape (10,) or None
        The digit reader's probabilities.
    tesseract_decisive : bool
        Tesseract was consulted and its vote changed the most probable digit.
    cnn_label : str or None
        What the picture network alone says (None without one).
    cnn_proba : array of shape (10,) or None
        The picture network's probabilities.
    """

    label: str | None
    confidence: float
    proba: np.ndarray
    best: str
    template_label: str
    tesseract_label: str | None
    template: TemplateEvidence = field(repr=False)
    tesseract: TesseractReading | None = field(default=None, repr=False)
    tesseract_consulted: bool = False
    seconds: float = 0.0
    reader_label: str | None = None
    reader_proba: np.ndarray | None = field(default=None, repr=False)
    tesseract_decisive: bool = False
    cnn_label: str | None = None
    cnn_proba: np.ndarray | None = field(default=None, repr=False)


def _softmax(s: np.ndarray) -> np.ndarray:
    p = np.exp(s - s.max())
    return p / p.sum()


class Recogniser(ClassifierMixin, BaseEstimator):
    """The digit reader, the template recogniser and the paper's Tesseract recogniser, combined.

    A scikit-learn classifier of knowledge models: ``X`` is a sequence of ``(Y, pen_down)`` pairs
    (:meth:`recognise`'s arguments), not a table. Built from the shipped files it is ready as it is (its
    fitted state is read from them on first use); :meth:`fit` refits the combination (weights, temperature,
    threshold) on given models of writers its members were not fitted on.

    Parameters
    ----------
    templates : str, Path or TemplateRecogniser
        Template file (default: the shipped one) or a fitted recogniser.
    tesseract : TesseractRecogniser or None
        The paper's recogniser; ``None`` with ``use_tesseract=True`` makes a default one.
    use_tesseract : bool
        False: never consult Tesseract (faster; it costs about a process start per model).
    tess_weight : float or None
        Exponent of the Tesseract channel; None: the reader file's (1 without a reader: plain naive Bayes).
    threshold : float or None
        Confidence below which the label is None; None: the reader file's (without one: the calibration's,
        else the template file's).
    calibration : str, Path or None
        Arm calibration file (the orientation prior and temperature of the templates on knowledge models
        made through an arm; without a reader also their Tesseract channel,
        gate and threshold); None: the template file's values and a uniform orientation prior. Applied
        only when ``templates`` is a path (a given recogniser is used as it is).
    tess_gate : float or None
        Tesseract is consulted only when the confidence without it is below this; None: the fitted one
        (1.0 without any: always, as the paper).
    reader : str, Path, DigitReader or None
        The digit reader's file (default: the shipped one) or a fitted reader; None: templates and
        Tesseract only.
    """

    def __init__(self, templates: str | Path | TemplateRecogniser = DEFAULT_TEMPLATES, *,
                 tesseract: TesseractRecogniser | None = None, use_tesseract: bool = True,
                 tess_weight: float | None = None, threshold: float | None = None,
                 calibration: str | Path | None = DEFAULT_CALIBRATION,
                 tess_gate: float | None = None, reader: str | Path | DigitReader | None = DEFAULT_READER) -> None:
        self.templates = templates
        self.tesseract = tesseract
        self.use_tesseract = use_tesseract
        self.tess_weight = tess_weight
        self.threshold = threshold
        self.calibration = calibration
        self.tess_gate = tess_gate
        self.reader = reader

    # the members and the combination's numbers are read from the files on first use (``__init__`` only stores)
    _SETUP = ("calibration_", "template_", "reader_", "cnn_", "template_weight_", "reader_weight_", "cnn_weight_",
              "temperature_",
              "channel_", "threshold_", "tess_weight_", "tess_gate_", "tesseract_", "classes_")

    def __getattr__(self, name: str) -> Any:
        if name in type(self)._SETUP and "_ready" not in self.__dict__ and "reader" in self.__dict__:
            self._setup()
            return getattr(self, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def set_params(self, **params: Any) -> "Recogniser":
        super().set_params(**params)
        for k in (*self._SETUP, "_ready"):  # read again on next use, with the new parameters
            self.__dict__.pop(k, None)
        return self

    def _setup(self) -> None:
        t = self.templates
        cal = load_calibration(self.calibration) if self.calibration is not None else {}
        self.calibration_ = cal
        if isinstance(t, TemplateRecogniser):
            self.template_ = t
        elif cal:
            self.template_ = TemplateRecogniser.load(
                t, orientation_prior=np.asarray(cal["orientation_prior"], float),
                temperature=float(cal["temperature"]), mlp_weight=float(cal["mlp_weight"]))
        else:
            self.template_ = TemplateRecogniser.load(t)
        r = self.reader
        self.reader_ = r if isinstance(r, DigitReader) or r is None else DigitReader.load(r)
        # the picture network is stored in the reader's file (a reader file without one: two members)
        self.cnn_ = getattr(self.reader_, "picture_net_", None)
        self.cnn_weight_ = 0.0
        if self.reader_ is not None:
            meta = getattr(self.reader_, "meta_", {})
            self.template_weight_ = float(meta.get("template_weight", 0.0))
            self.reader_weight_ = float(meta.get("reader_weight", 1.0))
            self.cnn_weight_ = float(meta.get("cnn_weight", 0.0)) if self.cnn_ is not None else 0.0
            self.temperature_ = float(meta.get("temperature", 1.0))
            default_tw = float(meta.get("tess_weight", 1.0))
            default_gate = float(meta.get("tess_gate", 1.0))
        else:
            meta = {**getattr(self.template_, "meta_", {}), **cal}
            self.template_weight_, self.temperature_, self.reader_weight_ = 1.0, 1.0, 0.0
            default_tw, default_gate = 1.0, float(cal.get("tess_gate", 1.0))
        self.channel_ = np.asarray(meta["tess_channel"]) if "tess_channel" in meta else \
            tess_channel_from_counts(np.eye(10, 11) * 5 + 0.5)
        self.threshold_ = float(self.threshold if self.threshold is not None else meta.get("threshold", 0.5))
        self.tess_weight_ = float(self.tess_weight if self.tess_weight is not None else default_tw)
        self.tess_gate_ = float(self.tess_gate if self.tess_gate is not None else default_gate)
        self.tesseract_ = (self.tesseract or TesseractRecogniser()) if self.use_tesseract else None
        self.classes_ = np.arange(10)
        self._ready = True

    @property
    def training_writers(self) -> set[str]:
        """Writers any part was fitted on (templates, reader): a test of unseen writers must avoid them all."""
        w = set(self.template_.template_writers)
        return w | self.reader_.training_writers if self.reader_ is not None else w

    def _score(self, ev: TemplateEvidence, reader_proba: np.ndarray | None,
               cnn_proba: np.ndarray | None = None) -> np.ndarray:
        lt = np.log(np.asarray(ev.proba, float) + 1e-12)
        if reader_proba is None:
            return lt
        s = self.reader_weight_ * np.log(np.asarray(reader_proba, float) + 1e-12) + self.template_weight_ * lt
        if cnn_proba is not None and self.cnn_weight_ > 0:
            s = s + self.cnn_weight_ * np.log(np.asarray(cnn_proba, float) + 1e-12)
        return s

    def combine(self, ev: TemplateEvidence, tr: TesseractReading | None, t0: float | None = None,
                reader_proba: np.ndarray | None = None, cnn_proba: np.ndarray | None = None) -> Recognition:
        """Combine the recognisers' evidence into a :class:`Recognition`."""
        s = self._score(ev, reader_proba, cnn_proba)
        before = int(s.argmax())
        if tr is not None:
            v = 10 if tr.label is None else int(tr.label)
            # likelihood of Tesseract's vote under each true digit (noisy channel)
            s = s + self.tess_weight_ * np.log(self.channel_[:, v])
        p = _softmax(s / self.temperature_)
        best = str(int(p.argmax()))
        conf = float(p.max())
        return Recognition(
            label=best if conf >= self.threshold_ else None, confidence=conf, proba=p,
            best=best, template_label=ev.label,
            tesseract_label=None if tr is None else tr.label, template=ev, tesseract=tr,
            tesseract_consulted=tr is not None,
            seconds=0.0 if t0 is None else time.perf_counter() - t0,
            reader_label=None if reader_proba is None else str(int(np.argmax(reader_proba))),
            reader_proba=reader_proba, tesseract_decisive=tr is not None and int(best) != before,
            cnn_label=None if cnn_proba is None else str(int(np.argmax(cnn_proba))), cnn_proba=cnn_proba)

    def confidence_without_tesseract(self, ev: TemplateEvidence, reader_proba: np.ndarray | None,
                                     cnn_proba: np.ndarray | None = None) -> float:
        """The combined confidence before Tesseract is asked (what the gate compares)."""
        return float(_softmax(self._score(ev, reader_proba, cnn_proba) / self.temperature_).max())

    def recognise(self, Y: np.ndarray, pen_down: np.ndarray) -> Recognition:
        """Recognise one knowledge model (Tesseract only if the others are not confident).

        Parameters
        ----------
        Y : array of shape (N, 2)
            Spatial-ISOMAP embedding in time order (upright through the arm; the templates also read
            the other 7 orientations, the reader only this one).
        pen_down : bool array of shape (N,)

        Raises
        ------
        ValueError
            NaN/inf, wrong shapes, or fewer than 5 ink samples.
        """
        t0 = time.perf_counter()
        ev = self.template_.recognise(Y, pen_down)
        pr = self.reader_.read(Y, pen_down) if self.reader_ is not None else None
        pc = self.cnn_.read(Y, pen_down) if self.cnn_ is not None and self.reader_ is not None else None
        consult = self.tesseract_ is not None and self.confidence_without_tesseract(ev, pr, pc) < self.tess_gate_
        tr = self.tesseract_.recognise(Y, pen_down) if consult else None
        return self.combine(ev, tr, t0, reader_proba=pr, cnn_proba=pc)

    # -- scikit-learn classifier: X is a sequence of knowledge models (Y, pen_down) ------------------------
    def _member_log_proba(self, X: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        lt = np.array([np.log(self.template_.recognise(Y, c).proba + 1e-12) for Y, c in X])
        if self.reader_ is None:
            return np.zeros_like(lt), lt, None
        lc = None if self.cnn_ is None else np.array([np.log(self.cnn_.read(Y, c) + 1e-12) for Y, c in X])
        return np.array([np.log(self.reader_.read(Y, c) + 1e-12) for Y, c in X]), lt, lc

    def fit(self, X: Any, y: Any, *, max_unlabelled: float = 0.01) -> "Recogniser":
        """Refit the combination on knowledge models of writers the members were not fitted on.

        Parameters
        ----------
        X : sequence of (Y, pen_down)
            Knowledge models (arrays of shape (N, 2) and (N,)).
        y : array-like of shape (n_models,)
            Their digits, 0-9.
        max_unlabelled : float
            Share of these models the threshold may leave unlabelled.

        Returns
        -------
        self : Recogniser
            ``reader_weight_``, ``template_weight_``, ``cnn_weight_``, ``temperature_``, ``threshold_`` refitted (see
            :func:`fit_combination`); the members and Tesseract's channel and gate as they were.
        """
        X = list(X)
        y = np.asarray(y).astype(int)
        if len(X) != len(y) or len(X) == 0:
            raise ValueError(f"Recogniser.fit: expected as many knowledge models as digits (at least one); got "
                             f"{len(X)} models and {len(y)} digits")
        lr, lt, lc = self._member_log_proba(X)
        if self.reader_ is None:
            fitted = fit_combination(lt, lt, y, max_unlabelled=max_unlabelled, shares=2)
            fitted["reader_weight"] = 0.0
            fitted["template_weight"] = 1.0
        else:
            fitted = fit_combination(lr, lt, y, log_p_cnn=lc, max_unlabelled=max_unlabelled)
        self.reader_weight_, self.template_weight_ = fitted["reader_weight"], fitted["template_weight"]
        self.cnn_weight_ = fitted["cnn_weight"]
        self.temperature_ = fitted["temperature"]
        self.threshold_ = float(self.threshold if self.threshold is not None else fitted["threshold"])
        self.fit_report_ = fitted
        return self

    def predict_proba(self, X: Any) -> np.ndarray:
        """Combined probabilities of shape (n_models, 10) (Tesseract as :meth:`recognise` consults it)."""
        return np.array([self.recognise(Y, c).proba for Y, c in X])

    def predict(self, X: Any) -> np.ndarray:
        """The most probable digit of each model, shape (n_models,) (the best guess: no abstention)."""
        return self.predict_proba(X).argmax(1)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.two_d_array = False  # knowledge models (Y, pen_down) of any length, not a table
        return tags
