"""Reading with memory (issue 28): the general readers and the person's own labelled models, combined.

The digits' :class:`MemoryReader` is the handwriting library's (:class:`isac_handwriting.reading.MemoryReader`:
the kernel vote and its combination, shared with the letters skill) over the ten digits, in the digit reader's
spaces, deciding with the combined recogniser's threshold.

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

from dataclasses import replace
from typing import Any

import numpy as np

from isac_handwriting.reading import DISAGREE_VOTE, MEMORY_ARRAYS, MemoryReading
from isac_handwriting.reading import MemoryReader as _Library

from ._combined import Recognition

__all__ = ["DISAGREE_VOTE", "MEMORY_ARRAYS", "MEMORY_SPACES", "MemoryReader", "MemoryReading"]

#: the spaces a model can be placed in -> the bandwidth ``h`` there (distances between unit vectors)
MEMORY_SPACES: dict[str, float] = {"reader": 0.3, "picture": 0.22, "features": 0.58}
#: the digits, in the order of the recogniser's probabilities
_DIGITS = [str(c) for c in range(10)]
_ERR_SPACE = "MemoryReader space: expected one of {want}, got {got!r}"


class MemoryReader(_Library):
    """The person's labelled digit models as nearest prototypes in a digit reader's space, combined with the
    general reading (the library's :class:`~isac_handwriting.reading.MemoryReader` over ``0``-``9``).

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
        super().__init__(_DIGITS, bandwidth=float(bandwidth if bandwidth is not None else MEMORY_SPACES[space]),
                         weight=weight, alpha=alpha)
        self.recogniser = recogniser
        self.space = space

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

    def read(self, Y: np.ndarray, pen_down: np.ndarray, general: Recognition, view: Any) -> tuple[Recognition,
                                                                                                  MemoryReading]:
        """The reading of a demonstration (``Y``, ``pen_down``) that the general readers read as ``general``, with
        the person's models of ``view`` (a :class:`~isac_arch.skills.MemoryView`): the combined
        :class:`Recognition` (its label None below the threshold: ask) and what the models said."""
        vote, reading = self.vote(Y, pen_down, view)
        reading.general_best, reading.general_confidence = general.best, float(general.confidence)
        if vote is None:
            return general, reading
        p = self.combine(general.proba, vote)
        best = _DIGITS[int(p.argmax())]
        conf = float(p.max())
        label = best if conf >= float(self.recogniser.threshold_) else None
        share = self.disagreement(vote, [best])
        if share is not None:
            # the person's own model, as near as their own demonstrations of one class lie, says another class
            # than the reading: the robot asks, its confidence no more than the share of the vote that is not it
            reading.disagree = True
            label, conf = None, conf * (1.0 - share)
        return replace(general, label=label, confidence=conf, proba=p, best=best), reading
