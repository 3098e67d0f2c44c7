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

Through the arm (``calibration``, the default: ``data/arm_calibration.npz``, built by
``python -m isac_skill_writing.recognition.calibrate_arm``) the knowledge model's orientation is
not arbitrary: the template recogniser weighs the 8 orientations by the prior measured on
calibration demonstrations, and temperature, MLP weight, Tesseract channel and threshold are
those fitted on knowledge models made through the arm. Tesseract costs about a process start per
model and is right less than half the time alone, so it is consulted only when the templates'
confidence is below ``tess_gate`` (fitted on the same demonstrations);
:attr:`Recognition.tesseract_consulted` says whether it was.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._tesseract import TesseractReading, TesseractRecogniser
from ._template import DEFAULT_TEMPLATES, TemplateEvidence, TemplateRecogniser

DEFAULT_CALIBRATION = Path(__file__).resolve().parent.parent / "data" / "arm_calibration.npz"
_ERR_CAL = ("arm calibration file {path} not found; rebuild it with `OPENBLAS_NUM_THREADS=1 python -m "
            "isac_skill_writing.recognition.calibrate_arm --data <the shared unipen-1a-dev.jsonl.gz>` "
            "or pass calibration=None")

__all__ = ["DEFAULT_CALIBRATION", "Recognition", "Recogniser", "fit_threshold", "load_calibration",
           "tess_channel_from_counts"]


def load_calibration(path: str | Path = DEFAULT_CALIBRATION) -> dict[str, np.ndarray]:
    """The arm calibration arrays (``reference`` (6, 2), ``orientation_prior`` (8,), ...)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(_ERR_CAL.format(path=path))
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def tess_channel_from_counts(counts: np.ndarray, prior: float = 1.0) -> np.ndarray:
    """P(vote | true digit) from counts of shape (10, 11) (column 10: no reading).

    Returns an array of shape (10, 11), rows summing to 1, with ``prior`` pseudo-counts.
    """
    c = np.asarray(counts, float) + prior
    return c / c.sum(1, keepdims=True)


def fit_threshold(proba: np.ndarray, max_unlabelled: float = 0.01) -> float:
    """Largest confidence threshold leaving at most ``max_unlabelled`` of models unlabelled.

    Parameters
    ----------
    proba : array of shape (n, 10)
        Combined probabilities on validation writers.
    max_unlabelled : float
        Share of the validation models that may be left for a person to label.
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
        Per-orientation Tesseract readings and its vote (None if Tesseract was not consulted).
    tesseract_consulted : bool
        Whether Tesseract was run (False: the templates were confident enough, or it is off).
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
    tesseract_consulted: bool = False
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
        Confidence below which the label is None; None: the calibration's, else the template
        file's.
    calibration : str, Path or None
        Arm calibration file (orientation prior, temperature, MLP weight, Tesseract channel and
        gate, threshold, fitted on knowledge models made through the arm); None: the template
        file's values and a uniform orientation prior (any orientation equally likely).
        Applied only when ``templates`` is a path (a given recogniser is used as it is).
    tess_gate : float or None
        Tesseract is consulted only when the templates' confidence is below this; None: the
        calibration's (1.0 without one: always, as the paper).
    """

    def __init__(self, templates: str | Path | TemplateRecogniser = DEFAULT_TEMPLATES, *,
                 tesseract: TesseractRecogniser | None = None, use_tesseract: bool = True,
                 tess_weight: float = 1.0, threshold: float | None = None,
                 calibration: str | Path | None = DEFAULT_CALIBRATION,
                 tess_gate: float | None = None) -> None:
        self.templates = templates
        self.tesseract = tesseract
        self.use_tesseract = use_tesseract
        self.tess_weight = tess_weight
        self.threshold = threshold
        self.calibration = calibration
        self.tess_gate = tess_gate
        self._setup()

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
        meta = {**getattr(self.template_, "meta_", {}), **cal}
        self.channel_ = np.asarray(meta["tess_channel"]) if "tess_channel" in meta else \
            tess_channel_from_counts(np.eye(10, 11) * 5 + 0.5)
        self.threshold_ = float(self.threshold if self.threshold is not None else
                                meta.get("threshold", 0.5))
        self.tess_gate_ = float(self.tess_gate if self.tess_gate is not None else
                                cal.get("tess_gate", 1.0))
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
            tesseract_consulted=tr is not None,
            seconds=0.0 if t0 is None else time.perf_counter() - t0)

    def recognise(self, Y: np.ndarray, pen_down: np.ndarray) -> Recognition:
        """Recognise one knowledge model (Tesseract only if the templates are not confident).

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
        consult = self.tesseract_ is not None and ev.confidence < self.tess_gate_
        tr = self.tesseract_.recognise(Y, pen_down) if consult else None
        return self.combine(ev, tr, t0)
