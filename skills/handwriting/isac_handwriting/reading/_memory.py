"""Reading with memory (issue 28): a person's labelled models as nearest prototypes beside the general readers.

A person's characters are their own: the general readers, fitted on other writers, read one person's 4 as 9
(or their ``u`` as ``v``) every time, and after the person corrects it the robot should read the next one
right. Long-term memory holds every model the person taught, with the label they confirmed or corrected. Each
stored model is placed in a reader's own space (``embed``: e.g. the hidden layers of its networks, where the
classes lie apart), once per model, and kept by its id. A new demonstration is read by the general readers
(``p_gen``, calibrated probabilities over :attr:`MemoryReader.classes`) and by its nearness to the person's
models, a kernel vote smoothed towards uniform:

    k_i = exp(-(d_i / h)^2)                                  d_i: distance to the person's model i
    q(c) = (alpha + sum_{i: y_i = c} k_i) / (K alpha + sum_i k_i)          K classes
    p(c) ∝ p_gen(c) q(c)^w

With no model near (every ``k_i`` small) ``q`` is uniform and the general reading stands as it was: the first
demonstration of a class reads as the general readers read it. A model of the person near the new one moves
the reading towards its label, as far as it is near. Where the person's models and the general readers
disagree, neither wins outright: the probability is split and falls below the skill's threshold, and the robot
asks; and where a model of the person lies as near as their own demonstrations of one class do (a vote of at
least ``disagree_vote``) and names another class than the reading, even a confident one, it asks too
(:meth:`MemoryReader.disagreement`). Labels are read from the memory at each reading, so a relabel or a
confirmation counts from the next demonstration on, with nothing rebuilt.

The skills give the space and the classes: the digits skill its digit reader's hidden layers over ``0``-``9``,
the letters skill its letter reader's over the 52 letters (each skill's bandwidth measured on its own
development writers: docs/benchmarks.md, docs/letters.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["DISAGREE_VOTE", "MEMORY_ARRAYS", "MemoryReader", "MemoryReading"]

#: the arrays of a stored behaviour model the memory reads: its knowledge model's embedding and the contact
MEMORY_ARRAYS = ("km.embedding01_", "contact")
#: a vote of at least this for a class (a model of the person about the bandwidth away, or nearer) that is not the
#: reading's is a disagreement of the person's models with the reading: the robot asks
DISAGREE_VOTE = 0.5
_ERR_PARAM = "MemoryReader parameter {name}: expected {want}, got {got!r}"


@dataclass
class MemoryReading:
    """What the person's models said about one demonstration (kept in the model's meta, ``recognised.memory``).

    ``models`` how many of the person's labelled models were read; ``nearest`` the ids, labels and distances of
    the three nearest; ``vote`` the kernel vote per class (``sum k_i``, in the order of the reader's classes);
    ``general_best`` what the general readers read; ``disagree`` whether the models' vote for a class not read
    was at least the reader's ``disagree_vote`` (the robot then asked)."""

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
    classes : sequence of str
        The labels the general reading's probabilities are over, in their order (a model labelled otherwise is
        no prototype and is not read).
    embed : callable ``(Y, pen_down) -> array of shape (n,)``, optional
        The place of one knowledge model (``Y`` (N, 2), ``pen_down`` (N,)) in the reader's space, of unit length;
        ``ValueError`` when there is too little ink. A subclass may override :meth:`embed` instead.
    bandwidth : float
        ``h`` of the kernel (distances between unit vectors: in (0, 2]).
    weight : float, default 1.0
        ``w``, the exponent of the memory's vote.
    alpha : float, default 0.05
        Pseudo-count per class of the vote: how near models must be before they move the reading.
    disagree_vote : float, default :data:`DISAGREE_VOTE`
        A vote at least this for a class the reading does not name makes the robot ask.
    """

    _parameter_constraints = {"bandwidth": (1e-6, 2.0), "weight": (0.0, 100.0), "alpha": (1e-9, 1e3),
                              "disagree_vote": (0.0, 1e6)}

    def __init__(self, classes: Sequence[str], *, embed: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                 bandwidth: float, weight: float = 1.0, alpha: float = 0.05,
                 disagree_vote: float = DISAGREE_VOTE) -> None:
        self.classes = [str(c) for c in classes]
        self.embed_fn = embed
        self.bandwidth = float(bandwidth)
        self.weight = float(weight)
        self.alpha = float(alpha)
        self.disagree_vote = float(disagree_vote)
        for name, (lo, hi) in self._parameter_constraints.items():
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise ValueError(_ERR_PARAM.format(name=name, want=f"a number in [{lo}, {hi}]", got=v))
        if len(set(self.classes)) != len(self.classes) or len(self.classes) < 2:
            raise ValueError(_ERR_PARAM.format(name="classes", want="two or more distinct labels", got=classes))
        self._index = {c: i for i, c in enumerate(self.classes)}
        #: (model id, created) -> its row in :attr:`matrix_`: each stored model is placed once
        self.places_: dict[tuple[str, float], int] = {}
        #: the places, one unit-length row per model placed (rows added as models are)
        self.matrix_ = np.zeros((0, 0))
        self._new: list[np.ndarray] = []

    def embed(self, Y: np.ndarray, pen_down: np.ndarray) -> np.ndarray:
        """The place of one knowledge model (``Y`` (N, 2), ``pen_down`` (N,)) in the space: array of shape (n,)."""
        if self.embed_fn is None:
            raise NotImplementedError("MemoryReader: give embed=, or override embed() in a subclass")
        return self.embed_fn(Y, pen_down)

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

    def vote(self, Y: np.ndarray, pen_down: np.ndarray, view: Any,
             models: Sequence[Any] | None = None) -> tuple[np.ndarray | None, MemoryReading]:
        """The kernel vote per class (array of shape (n_classes,); None: the person has no model to read) of the
        person's models of ``view`` (a :class:`~isac_arch.skills.MemoryView`; ``models``: its ``models()`` when the
        caller listed them already) on a demonstration (``Y``, ``pen_down``), and what they said (``models``,
        ``nearest``, ``vote`` filled in)."""
        listed = view.models() if models is None else models
        models, rows, ys = [], [], []
        for m in listed:  # one pass: a thousand models cost a millisecond here
            c = self._index.get(m.label)
            r = None if c is None else self.places_.get((m.id, float(m.created)))
            if c is not None and r is None:
                r = self.place(view, m)
            if r is not None:
                models.append(m)
                rows.append(r)
                ys.append(c)
        reading = MemoryReading(models=len(models))
        if not models:
            return None, reading
        x = self.embed(Y, pen_down)
        # unit vectors: |a - b|^2 = 2 - 2 a.b (one product with the places, no copy of them)
        d = np.sqrt(np.maximum(2.0 - 2.0 * (self._matrix() @ x)[np.asarray(rows, int)], 0.0))
        k = np.exp(-(d / self.bandwidth) ** 2)
        vote = np.bincount(np.asarray(ys, int), weights=k, minlength=len(self.classes))
        reading.nearest = [{"model": models[i].id, "label": models[i].label, "distance": round(float(d[i]), 4)}
                           for i in np.argsort(d)[:3]]
        reading.vote = [float(v) for v in vote]
        return vote, reading

    def combine(self, proba: np.ndarray, vote: np.ndarray) -> np.ndarray:
        """``p ∝ p_gen q^w``: the general reading's probabilities (n_classes,) with the vote smoothed to uniform."""
        q = (self.alpha + vote) / (len(self.classes) * self.alpha + vote.sum())
        s = np.log(np.asarray(proba, float) + 1e-12) + self.weight * np.log(q)
        p = np.exp(s - s.max())
        return p / p.sum()

    def disagreement(self, vote: np.ndarray, reading: Sequence[str | None]) -> float | None:
        """The share of the vote for a class none of ``reading`` names (the labels the reading stands for: the
        label, its twin of the other case, ...), when that class's vote is at least ``disagree_vote``: the
        person's own model, as near as their demonstrations of one class lie, says another class (the robot
        asks); None: no disagreement."""
        m = int(np.argmax(vote))
        if vote[m] < self.disagree_vote or self.classes[m] in set(reading):
            return None
        return float(vote[m] / vote.sum())
