"""The digit reader as the learning curve trains it (:mod:`.learning_curve`): a scikit-learn estimator, in a
module of its own so that the bench's module (whose verb ``isac --help`` lists) imports no scikit-learn."""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

__all__ = ["DigitReaderUpdates"]

_BATCH = 200  # the digit reader's mini-batch


class DigitReaderUpdates(ClassifierMixin, BaseEstimator):
    """:class:`DigitReader` with its default parameters, trained for ``max(40 epochs, min_updates)`` updates."""

    def __init__(self, min_updates: int = 400, random_state: int = 0):
        self.min_updates = min_updates
        self.random_state = random_state

    def fit(self, X: Any, y: Any) -> "DigitReaderUpdates":
        from isac_skill_writing.recognition import DigitReader

        default = DigitReader()
        per_epoch = max(1, int(np.ceil(len(X) / _BATCH)))
        epochs = max(default.max_iter, int(np.ceil(self.min_updates / per_epoch)))
        self.reader_ = DigitReader(max_iter=epochs, random_state=self.random_state).fit(X, np.asarray(y).astype(int))
        self.epochs_ = epochs
        self.classes_ = np.array([str(c) for c in self.reader_.classes_])  # the digits as the data labels them
        return self

    def predict(self, X: Any) -> np.ndarray:
        return self.classes_[self.reader_.predict(X)]
