"""The combined recogniser: calibrated template probability, Tesseract as a noisy channel.

Combination (naive Bayes / product of experts):

    p(c | model) ∝ p_template(c | model) * P(tesseract vote = t | c) ** tess_weight

``p_template`` is the template recogniser's calibrated probability (softmax temperature fitted
by maximum likelihood on validation writers). ``P(t | c)`` is Tesseract's confusion matrix,
11 columns (digits and "no reading"), measured on the same validation writers with a Laplace
prior. A vote from a reader that is right half the time moves the posterior only as far as
its measured reliability warrants, and a "no reading" is almost uninformative, so Tesseract is
a weak vote: it can settle a near-tie between templates, it cannot overrule a clear match.
Below ``threshold`` (fitted on validation writers so that about 1 % go unlabelled), the label
is None: the skill stores the model unlabelled and asks a person.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._tesseract import TesseractReading, TesseractRecogniser
from ._template import DEFAULT_TEMPLATES, TemplateEvidence, TemplateRecogniser

__all__ = ["Recognition", "Recogniser", "fit_threshold", "tess_channel_from_counts"]


def tess_channel_from_counts(counts: np.ndarray, prior: float = 1.0) -> np.ndarray:
    """P(vote | true digit) from counts of shape (10, 11) (column 10: no reading).

    Returns an array of shape (10, 11), rows summing to 1, with ``prior`` pseudo-counts.
    """
    c = np.asarray(counts, float) + prior
    return c / c.sum(1, keepdims=True)


def fit_threshold(proba: np.ndarray, y: np.ndarray, max_unlabelled: float = 0.01) -> float:
    """Largest confidence threshold leaving at most ``max_unlabelled`` of models unlabelled.

    Parameters
    ----------
    proba : array of shape (n, 10)
        Combined probabilities on validation writers.
    y : int array of shape (n,)
    """
    conf = np.sort(np.asarray(proba).max(1))
    k = int(np.floor(max_unlabelled * len(conf)))
    return float(conf[k]) if k > 0 else float(conf[0]) * 0.999


@dataclass
class Recognition:
    """The result of recognising one knowledge model.

    Attributes
    ----------
    label : str or None
        The digit, or None when ``confidence`` is below the threshold (ask a person).
    confidence : float
        Combined probability of the most probable digit, in [0, 1].
    proba : array of shape (10,)
        Combined probabilities.
    best : str
        Most probable digit even when ``label`` is None.
    template_label, tesseract_label : str or None
        What each recogniser alone says.
    template : TemplateEvidence
        Per-orientation template evidence (labels, distances), class distances, proba.
    tesseract : TesseractReading or None
        Per-orientation Tesseract readings and its vote (None if Tesseract was not used).
    seconds : float
        Wall time of this recognition.
    """

    label: str | None
    confidence: float
    proba: np.ndarray
    best: str
    template_label: str
    tesseract_label: str | None
    template: TemplateEvidence = field(repr=False)
    tesseract: TesseractReading | None = field(default=None, repr=False)
    seconds: float = 0.0


class Recogniser:
    """Template recogniser and the paper's Tesseract recogniser, combined.

    Parameters
    ----------
    templates : str, Path or TemplateRecogniser
        Template file (default: the shipped one) or a fitted recogniser.
    tesseract : TesseractRecogniser or None
        The paper's recogniser; ``None`` with ``use_tesseract=True`` makes a default one.
    use_tesseract : bool
        False: templates only (faster; Tesseract costs ~a process start per model).
    tess_weight : float
        Exponent of the Tesseract channel (1: plain naive Bayes).
    threshold : float or None
        Confidence below which the label is None; None: the one stored in the template file.
    """

    def __init__(self, templates: str | Path | TemplateRecogniser = DEFAULT_TEMPLATES, *,
                 tesseract: TesseractRecogniser | None = None, use_tesseract: bool = True,
                 tess_weight: float = 1.0, threshold: float | None = None) -> None:
        self.templates = templates
        self.tesseract = tesseract
        self.use_tesseract = use_tesseract
        self.tess_weight = tess_weight
        self.threshold = threshold
        self._setup()

    def _setup(self) -> None:
        t = self.templates
        self.template_ = t if isinstance(t, TemplateRecogniser) else TemplateRecogniser.load(t)
        meta = getattr(self.template_, "meta_", {})
        self.channel_ = np.asarray(meta["tess_channel"]) if "tess_channel" in meta else \
            tess_channel_from_counts(np.eye(10, 11) * 5 + 0.5)
        self.threshold_ = float(self.threshold if self.threshold is not None else
                                meta.get("threshold", 0.5))
        self.tesseract_ = (self.tesseract or TesseractRecogniser()) if self.use_tesseract \
            else None

    def combine(self, ev: TemplateEvidence, tr: TesseractReading | None,
                t0: float | None = None) -> Recognition:
        """Combine the two recognisers' evidence into a :class:`Recognition`."""
        p = np.asarray(ev.proba, float)
        if tr is not None:
            v = 10 if tr.label is None else int(tr.label)
            # likelihood of Tesseract's vote under each true digit (noisy channel)
            lp = np.log(p + 1e-12) + self.tess_weight * np.log(self.channel_[:, v])
            p = np.exp(lp - lp.max())
            p /= p.sum()
        best = str(int(p.argmax()))
        conf = float(p.max())
        return Recognition(
            label=best if conf >= self.threshold_ else None, confidence=conf, proba=p,
            best=best, template_label=ev.label,
            tesseract_label=None if tr is None else tr.label, template=ev, tesseract=tr,
            seconds=0.0 if t0 is None else time.perf_counter() - t0)

    def recognise(self, Y: np.ndarray, pen_down: np.ndarray) -> Recognition:
        """Recognise one knowledge model.

        Parameters
        ----------
        Y : array of shape (N, 2)
            Spatial-ISOMAP embedding in time order (any of the 8 orientations, any scale).
        pen_down : bool array of shape (N,)

        Raises
        ------
        ValueError
            NaN/inf, wrong shapes, or fewer than 5 ink samples.
        """
        t0 = time.perf_counter()
        ev = self.template_.recognise(Y, pen_down)
        tr = self.tesseract_.recognise(Y, pen_down) if self.tesseract_ is not None else None
        return self.combine(ev, tr, t0)
