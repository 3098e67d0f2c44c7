"""Reading with memory (issue 28): the general readers and the person's own labelled models, combined.

A person's digits are their own: the general readers, fitted on other writers, read one person's 4 as 9 every
time, and after the person corrects it the robot should read their next 4 right. Long-term memory holds every
model the person taught, with the label they confirmed or corrected. Each stored model is placed in the digit
reader's own space (:meth:`DigitReader.embed`: the hidden layers of its networks, where the classes lie apart;
or the picture network's, or the reader's standardised features), once per model, and kept by its id. A new
demonstration is read by the general readers (``p_gen``, the combined recogniser's calibrated probabilities)
and by its nearness to the person's models, a kernel vote smoothed towards uniform:

    k_i = exp(-(d_i / h)^2)                                  d_i: distance to the person's model i
    q(c) = (alpha + sum_{i: y_i = c} k_i) / (10 alpha + sum_i k_i)
    p(c) ∝ p_gen(c) q(c)^w

With no model near (every ``k_i`` small) ``q`` is uniform and the general reading stands as it was: the first
demonstration of a class reads as the general readers read it. A model of the person near the new one moves
the reading towards its label, as far as it is near. Where the person's models and the general readers
disagree, neither wins outright: the probability is split and falls below the recogniser's threshold, and
the robot asks (the model is stored unlabelled); and where a model of the person lies as near as their own
demonstrations of one class do (a vote of at least :data:`DISAGREE_VOTE`) and names another class than the
reading, even a confident one, it asks too. Labels are read from the memory at each reading, so a
relabel or a confirmation counts from the next demonstration on, with nothing rebuilt.

The bandwidth ``h`` is about three quarters of the median distance from a person's demonstration to their
nearest earlier one of the same class, in each space (measured on the development file's held-out writers,
table in docs/benchmarks.md); ``alpha`` and ``w`` were looked at on the same writers, where every setting
near them reads about as well (a plateau, not a point: docs/benchmarks.md). On those sessions the combined
confidence stays honest: the mean confidence of the labels given, 0.991, against their accuracy, 0.992.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ._combined import Recognition

__all__ = ["MEMORY_SPACES", "MemoryReader", "MemoryReading"]

#: the spaces a model can be placed in -> the bandwidth ``h`` there (distances between unit vectors)
MEMORY_SPACES: dict[str, float] = {"reader": 0.3, "picture": 0.22, "features": 0.58}
#: the arrays of a stored behaviour model the memory reads: its knowledge model's embedding and the contact
MEMORY_ARRAYS = ("km.embedding01_", "contact")
#: a vote of at least this for a class (a model of the person about the bandwidth away, or nearer) that is not the
#: reading's is a disagreement of the person's models with the reading: the robot asks
DISAGREE_VOTE = 0.5
#: the labels the memory reads (a model labelled otherwise is not a digit's prototype) -> their class
_CLASSES = {str(c): c for c in range(10)}
_ERR_SPACE = "MemoryReader space: expected one of {want}, got {got!r}"


@dataclass
class MemoryReading:
    """What the person's models said about one demonstration (kept in the model's meta, ``recognised.memory``).

    ``models`` how many of the person's labelled models were read; ``nearest`` the ids, labels and distances of
    the three nearest; ``vote`` the kernel vote per class (``sum k_i``); ``general_best`` what the general readers
    read; ``disagree`` whether the models' vote for a class not read was at least :data:`DISAGREE_VOTE` (the
    robot then asked)."""

    models: int
    nearest: list[dict[str, Any]] = field(default_factory=list)
    vote: list[float] = field(default_factory=list)
    general_best: str = ""
    general_confidence: float = 0.0
    disagree: bool = False

    def to_meta(self) -> dict[str, Any]:
        return {"models": self.models, "nearest": self.nearest, "vote": [round(v, 4) for v in self.vote],
                "general_best": self.general_best, "general_confidence": self.general_confidence,
                "disagree": self.disagree}


class MemoryReader:
    """The person's labelled models as nearest prototypes in a reader's space, combined with the general reading.

    Parameters
    ----------
    recogniser : Recogniser
        The general recogniser (its digit reader or picture network places the models; its threshold decides).
    space : {"reader", "picture", "features"}
        Where the models are placed: the digit reader's hidden layers, the picture network's hidden layer, or
        the digit reader's standardised features.
    bandwidth : float or None
        ``h`` of the kernel (None: the space's, :data:`MEMORY_SPACES`).
    weight : float
        ``w``, the exponent of the memory's vote.
    alpha : float
        Pseudo-count per class of the vote: how near models must be before they move the reading.
    """

    def __init__(self, recogniser: Any, *, space: str = "reader", bandwidth: float | None = None,
                 weight: float = 1.0, alpha: float = 0.05) -> None:
        if space not in MEMORY_SPACES:
            raise ValueError(_ERR_SPACE.format(want=sorted(MEMORY_SPACES), got=space))
        self.recogniser = recogniser
        self.space = space
        self.bandwidth = float(bandwidth if bandwidth is not None else MEMORY_SPACES[space])
        self.weight = float(weight)
        self.alpha = float(alpha)
        #: (model id, created) -> its row in :attr:`matrix_`: each stored model is placed once
        self.places_: dict[tuple[str, float], int] = {}
        #: the places, one unit-length row per model placed (rows added as models are)
        self.matrix_ = np.zeros((0, 0))
        self._new: list[np.ndarray] = []

    def embed(self, Y: np.ndarray, pen_down: np.ndarray) -> np.ndarray:
        """The place of one knowledge model (``Y`` (N, 2), ``pen_down`` (N,)) in the space: array of shape (n,)."""
        rec = self.recogniser
        if self.space == "picture":
            if rec.cnn_ is None:
                raise ValueError("MemoryReader space 'picture': the recogniser has no picture network")
            v = rec.cnn_.embed(Y, pen_down)
            return v / (np.linalg.norm(v) + 1e-9)
        if rec.reader_ is None:
            raise ValueError(f"MemoryReader space {self.space!r}: the recogniser has no digit reader")
        return rec.reader_.embed(Y, pen_down, space="hidden" if self.space == "reader" else "features")

    def place(self, view: Any, model: Any) -> int | None:
        """The row of :attr:`matrix_` of a listed model (``view.models()``' item), placed from its arrays the first
        time (None: its arrays are not at hand, or hold no knowledge model)."""
        key = (model.id, float(model.created))
        got = self.places_.get(key)
        if got is None:
            arrays = view.arrays(model.id)
            if not arrays or any(k not in arrays for k in MEMORY_ARRAYS):
                return None
            from isac_handwriting.skill import embed_full

            contact = np.asarray(arrays["contact"], bool)
            try:
                v = self.embed(embed_full(np.asarray(arrays["km.embedding01_"], float), contact), contact)
            except ValueError:  # too little ink to place: it is not a prototype
                return None
            got = self.places_[key] = len(self.matrix_) + len(self._new)
            self._new.append(v)
        return got

    def _matrix(self) -> np.ndarray:
        if self._new:
            self.matrix_ = np.vstack([self.matrix_.reshape(-1, len(self._new[0])), np.stack(self._new)])
            self._new = []
        return self.matrix_

    def read(self, Y: np.ndarray, pen_down: np.ndarray, general: Recognition, view: Any) -> tuple[Recognition,
                                                                                                  MemoryReading]:
        """The reading of a demonstration (``Y``, ``pen_down``) that the general readers read as ``general``, with
        the person's models of ``view`` (a :class:`~isac_arch.skills.MemoryView`): the combined
        :class:`Recognition` (its label None below the threshold: ask) and what the models said."""
        models, rows, ys = [], [], []
        for m in view.models():  # one pass: a thousand models cost a millisecond here
            c = _CLASSES.get(m.label)
            r = None if c is None else self.places_.get((m.id, float(m.created)))
            if c is not None and r is None:
                r = self.place(view, m)
            if r is not None:
                models.append(m)
                rows.append(r)
                ys.append(c)
        reading = MemoryReading(models=len(models), general_best=general.best,
                                general_confidence=float(general.confidence))
        if not models:
            return general, reading
        x = self.embed(Y, pen_down)
        y = np.asarray(ys, int)
        # unit vectors: |a - b|^2 = 2 - 2 a.b (one product with the places, no copy of them)
        d = np.sqrt(np.maximum(2.0 - 2.0 * (self._matrix() @ x)[np.asarray(rows, int)], 0.0))
        k = np.exp(-(d / self.bandwidth) ** 2)
        vote = np.bincount(y, weights=k, minlength=10)
        q = (self.alpha + vote) / (10 * self.alpha + vote.sum())
        s = np.log(np.asarray(general.proba, float) + 1e-12) + self.weight * np.log(q)
        p = np.exp(s - s.max())
        p /= p.sum()
        best = str(int(p.argmax()))
        conf = float(p.max())
        near = np.argsort(d)[:3]
        reading.nearest = [{"model": models[i].id, "label": models[i].label, "distance": round(float(d[i]), 4)}
                           for i in near]
        reading.vote = [float(v) for v in vote]
        m = int(vote.argmax())
        label = best if conf >= float(self.recogniser.threshold_) else None
        if vote[m] >= DISAGREE_VOTE and str(m) != best:
            # the person's own model, as near as their own demonstrations of one class lie, says another class
            # than the reading: the robot asks, its confidence no more than the share of the vote that is not it
            reading.disagree = True
            label, conf = None, conf * (1.0 - float(vote[m] / vote.sum()))
        return replace(general, label=label, confidence=conf, proba=p, best=best), reading
