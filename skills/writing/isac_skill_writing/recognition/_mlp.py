"""The readers' small networks on scikit-learn's :class:`~sklearn.neural_network.MLPClassifier`.

scikit-learn's Adam keeps one learning rate; the readers' networks are trained with a cosine schedule (the rate
falls from ``learning_rate`` to 0 over the epochs: networks differing only in their seed read the same validation
writers 97.7 to 98.2 % with it, 97.4 to 97.9 % at a constant rate, data/README.md), so :func:`fit_mlp` runs one
``partial_fit`` epoch at a time and sets the rate of the estimator's Adam before each. The fitted estimators are
stored as their arrays (:func:`mlp_arrays`, float16, no pickles) and rebuilt from them (:func:`mlp_from_arrays`);
:func:`hidden_activations` reads a network's hidden layers from its ``coefs_`` and ``intercepts_`` (the spaces the
reader with memory places a person's models in).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.exceptions import ConvergenceWarning
from sklearn.neural_network import MLPClassifier
from sklearn.preprocessing import LabelBinarizer

__all__ = ["fit_mlp", "hidden_activations", "mlp_arrays", "mlp_from_arrays"]

_ERR_ARRAYS = "mlp_from_arrays: expected [W1, b1, ..., WL, bL] with W_i (n_in, n_out) and b_i (n_out,), got shapes {got}"


def fit_mlp(X: ArrayLike, y: ArrayLike, *, hidden: tuple[int, ...] = (256,), max_iter: int = 40,
            batch_size: int = 200, learning_rate: float = 1e-3, alpha: float = 1e-4, random_state: int = 0,
            sample_weight: ArrayLike | None = None, log: Callable[[str], None] | None = None) -> MLPClassifier:
    """A ReLU :class:`MLPClassifier` fitted by Adam, its rate falling along a cosine over ``max_iter`` epochs.

    Parameters
    ----------
    X : array of shape (n_samples, n_features)
        float32 keeps the network in float32 (half the memory and time of float64).
    y : int array of shape (n_samples,)
    hidden : tuple of int
        Units of each hidden layer.
    max_iter : int
        Epochs; epoch ``e`` (from 0) runs at ``learning_rate * (1 + cos(pi e / max_iter)) / 2``.
    batch_size : int
    learning_rate : float
    alpha : float
        scikit-learn's L2 penalty (per mini-batch: the gradient of a weight gets ``alpha * w / batch_size``).
    random_state : int
        Seeds the initial weights and every epoch's shuffle (one stream through the epochs).
    sample_weight : array of shape (n_samples,), optional
        Each sample's weight in the loss, scaled to mean 1 (the learning rate and ``alpha`` mean what they mean
        without it).
    log : callable, optional
        Called with a line after each epoch.

    Returns
    -------
    MLPClassifier
        Fitted; its ``random_state`` is the int given.
    """
    X = np.asarray(X)
    y = np.asarray(y)
    sw = None if sample_weight is None else np.asarray(sample_weight, float) / float(np.mean(sample_weight))
    # a RandomState, not the int: partial_fit seeds from random_state at every call, and an int would shuffle
    # every epoch the same way
    net = MLPClassifier(hidden_layer_sizes=tuple(hidden), activation="relu", solver="adam", alpha=alpha,
                        batch_size=min(batch_size, len(X)), learning_rate_init=learning_rate, max_iter=max_iter, shuffle=True,
                        random_state=np.random.RandomState(random_state))
    classes = np.unique(y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for epoch in range(max_iter):
            rate = learning_rate * 0.5 * (1.0 + np.cos(np.pi * epoch / max_iter))  # cosine schedule
            if epoch:
                net._optimizer.learning_rate_init = rate  # the estimator's Adam, made by its first partial_fit
            net.partial_fit(X, y, sample_weight=sw, classes=classes)
            if log is not None:
                log(f"epoch {epoch + 1}/{max_iter}: loss {net.loss_:.4f}")
    net.random_state = random_state
    return net


def mlp_arrays(net: MLPClassifier) -> list[NDArray]:
    """``[W1, b1, ..., WL, bL]`` of a fitted network (what :func:`mlp_from_arrays` reads back)."""
    return [a for W, b in zip(net.coefs_, net.intercepts_) for a in (W, b)]


def mlp_from_arrays(arrays: Sequence[ArrayLike], *, classes: ArrayLike | None = None) -> MLPClassifier:
    """A fitted ReLU :class:`MLPClassifier` (softmax output) from its layers.

    Parameters
    ----------
    arrays : sequence of arrays
        ``[W1, b1, ..., WL, bL]``, ``W_i`` of shape (n_in, n_out), ``b_i`` of shape (n_out,); kept as float32.
    classes : array of shape (n_classes,), optional
        The labels of the outputs; default ``0 .. n_classes - 1``.

    Returns
    -------
    MLPClassifier
        ``predict_proba``, ``predict`` and :func:`hidden_activations` work as on one fitted by scikit-learn.
    """
    A = [np.asarray(a, np.float32) for a in arrays]
    Ws, bs = A[0::2], A[1::2]
    ok = (len(A) >= 4 and len(A) % 2 == 0 and all(W.ndim == 2 and b.shape == (W.shape[1],) for W, b in zip(Ws, bs))
          and all(a.shape[1] == b.shape[0] for a, b in zip(Ws[:-1], Ws[1:])))
    if not ok:
        raise ValueError(_ERR_ARRAYS.format(got=[a.shape for a in A]))
    n_out = Ws[-1].shape[1]
    classes = np.arange(n_out) if classes is None else np.asarray(classes)
    net = MLPClassifier(hidden_layer_sizes=tuple(W.shape[1] for W in Ws[:-1]), activation="relu")
    net.coefs_, net.intercepts_ = Ws, bs
    net.n_layers_, net.n_outputs_, net.out_activation_ = len(Ws) + 1, n_out, "softmax"
    net.n_features_in_, net.classes_ = Ws[0].shape[0], classes
    net._label_binarizer = LabelBinarizer().fit(classes)
    net.n_iter_ = 0
    return net


def hidden_activations(net: MLPClassifier, X: ArrayLike) -> list[NDArray]:
    """Each hidden layer's ReLU activity for inputs ``X`` of shape (n, n_features) (or (n_features,)): a list of
    arrays of shape (n, units) (or (units,))."""
    h = np.asarray(X)
    out = []
    for W, b in zip(net.coefs_[:-1], net.intercepts_[:-1]):
        h = np.maximum(h @ W + b, 0.0)
        out.append(h)
    return out
