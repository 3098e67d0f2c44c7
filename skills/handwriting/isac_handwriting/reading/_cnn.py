"""A small convolutional network on the picture of the ink: a reader of another kind.

The digit reader sees engineered descriptions (the resampled path, direction maps, gradient histograms); the
templates match paths (an elastic matcher, DTW against other writers' models, was tried and made the same
mistakes as they do). This one learns its own local features from pixels, as readers
of the page do: the 28 x 28 picture of the knowledge model's ink (:func:`ink_picture`, the digit reader's
picture, no order of writing at all), two 'valid' convolutions (5 x 5, 16 maps; 3 x 3, 32 maps), each followed
by ReLU and a 2 x 2 max-pool, a hidden layer of 128 ReLU units and a softmax.

It is trained with PyTorch (the build extra, ``pip install -e 'skills/handwriting[build]'``: only :meth:`fit`
imports it), by Adam with a cosine learning-rate schedule (as the digit reader's networks), each picture's loss
weighed; the fitted network is exported to ONNX and run by OpenCV's ``cv2.dnn`` (a dependency already), so
reading needs neither PyTorch nor ONNX's own packages. The forward pass of one picture is about a million
multiply-adds (a fraction of a millisecond).
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.exceptions import NotFittedError

from ._ink import ink_strokes
from ._params import check_ranges
from ._reader_features import SIDE, ink_picture

__all__ = ["PictureNet", "ink_picture"]

_ERR_PARAM = "PictureNet parameter {name}: expected {want}, got {got!r}"
_ERR_X = "PictureNet: expected finite pictures of shape (n, 28, 28), got shape {got}"
_ERR_TORCH = ("PictureNet.fit trains with PyTorch, the handwriting library's build extra: "
              "pip install -e 'skills/handwriting[build]' (reading a fitted network needs only OpenCV)")
_ERR_FILE = "picture network file {path} not found; rebuild the digit reader (python -m isac_skill_writing.build.reader)"
#: the ONNX graph's names: the input pictures (n, 1, 28, 28) and its two outputs
_INPUT, _OUTPUTS = "picture", ("log_proba", "hidden")
#: the ONNX operator set exported (``cv2.dnn.readNetFromONNX`` reads it)
OPSET = 18


def _module(hidden: int, n_classes: int = 10):
    # the network as a torch module (build only): conv 5x5 1->16 (28 -> 24, pool 12), conv 3x3 16->32 (12 -> 10,
    # pool 5), dense 800 -> hidden -> classes; forward gives (log-probabilities, hidden activity)
    import torch

    class _Net(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.conv1 = torch.nn.Conv2d(1, 16, 5)
            self.conv2 = torch.nn.Conv2d(16, 32, 3)
            self.dense = torch.nn.Linear(32 * 5 * 5, hidden)
            self.out = torch.nn.Linear(hidden, n_classes)

        def forward(self, x):
            x = torch.nn.functional.max_pool2d(torch.relu(self.conv1(x)), 2)
            x = torch.nn.functional.max_pool2d(torch.relu(self.conv2(x)), 2)
            h = torch.relu(self.dense(torch.flatten(x, 1)))
            return torch.log_softmax(self.out(h), 1), h

    return _Net()


def _onnx_bytes(module) -> bytes:
    # the module exported to ONNX (batch size free), its weights inside the one file
    import torch

    module.eval()
    batch = torch.export.Dim("batch", min=1, max=100_000)
    quiet = logging.getLogger("torch.onnx")  # its notices (torchvision's operators not registered) are not ours
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():  # nor its deprecation notices
            warnings.simplefilter("ignore", FutureWarning)
            program = torch.onnx.export(module, (torch.zeros(2, 1, SIDE, SIDE),), input_names=[_INPUT],
                                        output_names=list(_OUTPUTS), opset_version=OPSET, dynamo=True,
                                        dynamic_shapes=({0: batch},), external_data=False, verbose=False)
    finally:
        quiet.setLevel(level)
    return program.model_proto.SerializeToString()


class PictureNet(ClassifierMixin, BaseEstimator):
    """A small convolutional network on 28 x 28 pictures of ink (:func:`ink_picture`), run from ONNX by ``cv2.dnn``.

    Parameters
    ----------
    hidden : int
        Units of the hidden dense layer.
    max_iter : int
        Adam epochs (the learning rate falls from ``learning_rate`` to 0 along a cosine).
    learning_rate : float
    alpha : float
        L2 penalty on the weights (added to their gradient, as Adam's ``weight_decay``; none on the biases).
    batch_size : int
    random_state : int

    Attributes
    ----------
    onnx_ : bytes
        The fitted network as an ONNX model (what :meth:`save` writes and ``cv2.dnn`` runs).
    """

    _parameter_constraints = {"hidden": (int, 1, 4096), "max_iter": (int, 1, 1000), "learning_rate": (float, 1e-6, 1.0),
                              "alpha": (float, 0.0, 1.0), "batch_size": (int, 1, 100_000)}

    def __init__(self, *, hidden: int = 128, max_iter: int = 8, learning_rate: float = 1e-3, alpha: float = 1e-4,
                 batch_size: int = 128, random_state: int = 0) -> None:
        self.hidden = hidden
        self.max_iter = max_iter
        self.learning_rate = learning_rate
        self.alpha = alpha
        self.batch_size = batch_size
        self.random_state = random_state

    def _check_params(self) -> None:
        check_ranges(self, _ERR_PARAM)

    @staticmethod
    def _check_X(X: ArrayLike) -> NDArray:
        X = np.asarray(X, np.float32)
        if X.ndim != 3 or X.shape[1:] != (SIDE, SIDE) or not np.all(np.isfinite(X)):
            raise ValueError(_ERR_X.format(got=X.shape))
        return X

    def fit(self, X: ArrayLike, y: ArrayLike, sample_weight: ArrayLike | None = None, *, log=None) -> "PictureNet":
        """Fit on pictures (n, 28, 28) and digits 0-9 (n,); ``sample_weight`` (n,) weighs each one's loss.

        Trains with PyTorch (the build extra; ``ImportError`` naming it if missing), then exports ``onnx_``."""
        self._check_params()
        X = self._check_X(X)
        y = np.asarray(y).astype(int)
        if y.shape != (len(X),) or set(np.unique(y)) != set(range(10)):
            raise ValueError(f"PictureNet.fit: expected one digit per picture and every digit 0-9 among them; got "
                             f"{len(y)} labels for {len(X)} pictures")
        sw = np.ones(len(X)) if sample_weight is None else np.asarray(sample_weight, float)
        if sw.shape != y.shape or not np.all(np.isfinite(sw)) or np.any(sw < 0) or not sw.sum() > 0:
            raise ValueError(f"PictureNet.fit: expected finite non-negative sample weights of shape {y.shape}, not "
                             f"all 0")
        try:
            import torch
        except ImportError as e:
            raise ImportError(_ERR_TORCH) from e
        torch.manual_seed(self.random_state)
        net = _module(self.hidden)
        for layer in (net.conv1, net.conv2, net.dense, net.out):  # He initialisation, zero biases
            torch.nn.init.kaiming_normal_(layer.weight, nonlinearity="relu")
            torch.nn.init.zeros_(layer.bias)
        weights = [p for n, p in net.named_parameters() if n.endswith("weight")]
        biases = [p for n, p in net.named_parameters() if n.endswith("bias")]
        opt = torch.optim.Adam([{"params": weights, "weight_decay": self.alpha}, {"params": biases}],
                               lr=self.learning_rate)
        schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=self.max_iter)  # per epoch, to 0
        Xt = torch.from_numpy(X[:, None])
        yt = torch.from_numpy(y)
        swt = torch.from_numpy((sw / sw.mean()).astype(np.float32))  # mean 1: the rate means what it means
        rng = np.random.default_rng(self.random_state)
        net.train()
        for epoch in range(self.max_iter):
            order = torch.from_numpy(rng.permutation(len(X)))
            total = 0.0
            for s in range(0, len(X), self.batch_size):
                idx = order[s:s + self.batch_size]
                logp, _ = net(Xt[idx])
                loss = (torch.nn.functional.nll_loss(logp, yt[idx], reduction="none") * swt[idx]).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(idx)
            schedule.step()
            if log is not None:
                log(f"PictureNet epoch {epoch + 1}/{self.max_iter}: loss {total / len(X):.4f}")
        self.onnx_ = _onnx_bytes(net)
        self.classes_ = np.arange(10)
        self._dnn = None
        return self

    # -- reading: the ONNX model in cv2.dnn ------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "onnx_"):
            raise NotFittedError("PictureNet is not fitted: call fit(X, y) or load it with the digit reader file")

    def _forward(self, X: NDArray) -> tuple[NDArray, NDArray]:
        if getattr(self, "_dnn", None) is None:  # made once per process (a cv2.dnn.Net is not pickled)
            self._dnn = cv2.dnn.readNetFromONNX(np.frombuffer(self.onnx_, np.uint8))
        self._dnn.setInput(np.ascontiguousarray(X[:, None]), _INPUT)
        logp, h = self._dnn.forward(list(_OUTPUTS))
        return logp, h

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("_dnn", None)
        return state

    def predict_log_proba(self, X: ArrayLike) -> NDArray:
        """Log-probabilities of shape (n, 10)."""
        self._check_fitted()
        X = self._check_X(X)
        out = [self._forward(X[s:s + 512])[0] for s in range(0, len(X), 512)]
        return np.concatenate(out).astype(float) if out else np.zeros((0, 10))

    def predict_proba(self, X: ArrayLike) -> NDArray:
        """Probabilities of shape (n, 10)."""
        return np.exp(self.predict_log_proba(X))

    def embed(self, Y: ArrayLike, pen_down: ArrayLike) -> NDArray:
        """The hidden layer's activity (array of shape (hidden,)) for one knowledge model (``Y`` (N, 2), ``pen_down``
        (N,)): the network's own description of the picture, where pictures of one class lie together (a reader
        with memory finds a person's stored models near a new one there)."""
        self._check_fitted()
        x = ink_picture(ink_strokes(np.asarray(Y), np.asarray(pen_down)))[None]
        return self._forward(x)[1][0].astype(float)

    def predict(self, X: ArrayLike) -> NDArray:
        """Most probable digit, shape (n,)."""
        return self.predict_log_proba(X).argmax(1)

    def read(self, Y: ArrayLike, pen_down: ArrayLike) -> NDArray:
        """Probabilities of shape (10,) of one knowledge model (Y of shape (N, 2), pen_down of shape (N,)).

        Raises
        ------
        ValueError
            NaN/inf, wrong shapes, or too little ink (see :func:`ink_strokes`).
        """
        return self.predict_proba(ink_picture(ink_strokes(np.asarray(Y), np.asarray(pen_down)))[None])[0]

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.two_d_array = False  # pictures (n, 28, 28), not a table
        tags.input_tags.three_d_array = True
        return tags

    # -- stored beside the digit reader: the ONNX file, and the parameters as ``cnn_*`` arrays of its .npz -------
    def save(self, path: str | Path) -> dict[str, NDArray]:
        """Write the ONNX model to ``path``; returns the arrays (``cnn_file``, ``cnn_params``, ``cnn_rates``) that
        :meth:`from_arrays` reads it back with."""
        self._check_fitted()
        path = Path(path)
        path.write_bytes(self.onnx_)
        return {"cnn_file": np.array(path.name), "cnn_params": np.array([self.hidden, self.max_iter, self.batch_size,
                                                                        self.random_state]),
                "cnn_rates": np.array([self.learning_rate, self.alpha])}

    @classmethod
    def from_arrays(cls, z, folder: str | Path) -> "PictureNet | None":
        """A PictureNet from :meth:`save`'s arrays (a dict or an open ``.npz``) and its ONNX file in ``folder``;
        None if the arrays are not there."""
        files = getattr(z, "files", z)
        if "cnn_params" not in files:
            return None
        hidden, max_iter, batch, seed = (int(v) for v in z["cnn_params"])
        lr, alpha = (float(v) for v in z["cnn_rates"])
        net = cls(hidden=hidden, max_iter=max_iter, learning_rate=lr, alpha=alpha, batch_size=batch,
                  random_state=seed)
        path = Path(folder) / (str(z["cnn_file"]) if "cnn_file" in files else "digit_reader.onnx")
        if not path.exists():
            raise FileNotFoundError(_ERR_FILE.format(path=path))
        net.onnx_ = path.read_bytes()
        net.classes_ = np.arange(10)
        net._dnn = None
        return net

    @classmethod
    def from_layers(cls, layers: list[ArrayLike], **params: Any) -> "PictureNet":
        """A fitted PictureNet from the numpy layers of the network the first readers stored (``cnn_0`` ... ``cnn_7``
        of a digit reader file before ONNX: ``[W1 (25, 16), b1, W2 (144, 32), b2, W3 (800, hidden), b3, W4, b4]``,
        convolution rows in (row, column, channel) order, dense rows in (row, column, channel) order of the
        pooled maps); needs PyTorch (to export the ONNX model), as :meth:`fit` does."""
        import torch

        W1, b1, W2, b2, W3, b3, W4, b4 = [torch.tensor(np.asarray(a, np.float32)) for a in layers]
        net = cls(hidden=W3.shape[1], **params)
        m = _module(net.hidden)
        with torch.no_grad():
            m.conv1.weight[:] = W1.T.reshape(16, 1, 5, 5)
            m.conv1.bias[:] = b1
            m.conv2.weight[:] = W2.reshape(3, 3, 16, 32).permute(3, 2, 0, 1)
            m.conv2.bias[:] = b2
            m.dense.weight[:] = W3.reshape(5, 5, 32, -1).permute(3, 2, 0, 1).reshape(-1, 800)
            m.dense.bias[:] = b3
            m.out.weight[:] = W4.T
            m.out.bias[:] = b4
        net.onnx_ = _onnx_bytes(m)
        net.classes_ = np.arange(10)
        net._dnn = None
        return net
