"""The readers' networks on libraries (issue 28): scikit-learn's MLPClassifier for the MLPs, a picture network
trained with PyTorch (the build extra) and read from its ONNX file by OpenCV's cv2.dnn."""

from __future__ import annotations

import pickle
import subprocess
import sys

import numpy as np
import pytest
from numpy.lib.stride_tricks import sliding_window_view

from isac_handwriting.reading import PictureNet, ink_picture
from isac_handwriting.strokes import load_characters
from isac_skill_writing.recognition import DEFAULT_READER, DigitReader
from isac_skill_writing.recognition._mlp import fit_mlp, hidden_activations, mlp_arrays, mlp_from_arrays

from digit_data import FIXTURE  # 50 digits, one of each label from each of five held-out writers


@pytest.fixture(scope="module")
def pictures():
    digits = [d for d in load_characters(FIXTURE) if sum(map(len, d.strokes_mm())) >= 5]
    return np.array([ink_picture(d.strokes_mm()) for d in digits]), np.array([int(d.label) for d in digits])


def _blobs(n=300, seed=0):
    rng = np.random.default_rng(seed)
    centres = rng.normal(0, 3, (4, 6))
    y = np.arange(n) % 4
    return (centres[y] + rng.normal(0, 1, (n, 6))).astype(np.float32), y


def test_fit_mlp_follows_the_cosine_schedule_and_learns():
    X, y = _blobs()
    net = fit_mlp(X, y, hidden=(16,), max_iter=10, batch_size=50, learning_rate=1e-2, random_state=3)
    # the last epoch ran at rate (1 + cos(9 pi / 10)) / 2 of the first: the schedule, not scikit-learn's constant
    assert net._optimizer.learning_rate_init == pytest.approx(1e-2 * 0.5 * (1 + np.cos(0.9 * np.pi)))
    assert net.random_state == 3 and net.coefs_[0].dtype == np.float32  # float32 in, float32 network
    assert (net.predict(X) == y).mean() > 0.95


def _int_seeded(X, y, epochs):
    # what fit_mlp would be with the int seed given to scikit-learn: partial_fit reseeds from it at every call
    from sklearn.neural_network import MLPClassifier

    net = MLPClassifier(hidden_layer_sizes=(8,), batch_size=40, learning_rate_init=1e-3, random_state=1)
    for e in range(epochs):
        if e:
            net._optimizer.learning_rate_init = 1e-3 * 0.5 * (1 + np.cos(np.pi * e / epochs))
        net.partial_fit(X, y, classes=np.arange(4))
    return net


def test_fit_mlp_shuffles_each_epoch_anew():
    # regression: with the int seed scikit-learn reseeds at every partial_fit, and every epoch saw the batches in
    # the first epoch's order; fit_mlp draws the epochs' orders from one stream. The first epoch is the same
    X, y = _blobs()
    np.testing.assert_allclose(fit_mlp(X, y, hidden=(8,), max_iter=1, batch_size=40, random_state=1).coefs_[0],
                               _int_seeded(X, y, 1).coefs_[0], atol=1e-6)
    a = fit_mlp(X, y, hidden=(8,), max_iter=3, batch_size=40, random_state=1)
    assert np.abs(a.coefs_[0] - _int_seeded(X, y, 3).coefs_[0]).max() > 1e-4
    np.testing.assert_array_equal(a.coefs_[0], fit_mlp(X, y, hidden=(8,), max_iter=3, batch_size=40,
                                                       random_state=1).coefs_[0])  # seeded


def test_mlp_from_arrays_reads_as_the_fitted_network():
    X, y = _blobs()
    net = fit_mlp(X, y, hidden=(12, 7), max_iter=5, random_state=0)
    back = mlp_from_arrays(mlp_arrays(net))
    np.testing.assert_allclose(back.predict_proba(X), net.predict_proba(X), atol=1e-6)
    np.testing.assert_array_equal(back.predict(X), net.predict(X))
    h1, h2 = hidden_activations(back, X)
    assert h1.shape == (len(X), 12) and h2.shape == (len(X), 7) and h1.min() >= 0
    np.testing.assert_allclose(h1, np.maximum(X @ net.coefs_[0] + net.intercepts_[0], 0), atol=1e-6)
    with pytest.raises(ValueError, match=r"got shapes \[\(6, 12\), \(5,\)"):
        mlp_from_arrays([net.coefs_[0], np.zeros(5), net.coefs_[1], net.intercepts_[1]])


def test_shipped_picture_network_is_an_onnx_file_read_by_cv2_dnn(pictures):
    reader = DigitReader.load(DEFAULT_READER)
    net = reader.picture_net_
    X, y = pictures
    assert net.onnx_ == DEFAULT_READER.with_suffix(".onnx").read_bytes()  # the file beside the reader
    p = net.predict_proba(X)
    np.testing.assert_allclose(p.sum(1), 1.0, atol=1e-5)
    # upright pen paths of five held-out writers (not taught through the arm): the shipped network reads 47 of these
    # 50; the floor allows two more misses. A batch reads as one picture at a time does
    assert (p.argmax(1) == y).mean() >= 0.9
    np.testing.assert_allclose(np.vstack([net.predict_proba(x[None]) for x in X[:5]]), p[:5], atol=1e-5)
    h = net.embed(np.array([[0, 0], [0, 1.0], [0.05, 2.0], [0.1, 3.0], [0.1, 4.0], [0.1, 5.0]]), np.ones(6, bool))
    assert h.shape == (net.hidden,) and h.min() >= 0
    again = pickle.loads(pickle.dumps(net))  # the build's worker processes send fitted networks back
    np.testing.assert_allclose(again.predict_proba(X[:3]), p[:3], atol=1e-6)


def test_reading_loads_neither_torch_nor_onnx():
    code = ("import sys, numpy as np\n"
            "from isac_skill_writing.recognition import DigitReader\n"
            "r = DigitReader.load()\n"
            "Y = np.c_[np.zeros(40), np.linspace(0, 1, 40)]\n"
            "p = r.read(Y, np.ones(40, bool)); q = r.picture_net_.read(Y, np.ones(40, bool))\n"
            "print(round(float(p.sum()), 3), round(float(q.sum()), 3), "
            "sorted(m for m in ('torch', 'onnx', 'onnxscript') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["1.0", "1.0", "[]"]


def _numpy_forward(layers, x):
    # the first readers' numpy network (before ONNX), as they computed it: a reference for the conversion
    W1, b1, W2, b2, W3, b3, W4, b4 = layers
    B = len(x)
    pool = lambda h: h.reshape(B, h.shape[1] // 2, 2, h.shape[2] // 2, 2, -1).max((2, 4))  # noqa: E731
    h1 = pool(np.maximum(sliding_window_view(x, (5, 5), axis=(1, 2)).reshape(B * 576, 25) @ W1 + b1, 0)
              .reshape(B, 24, 24, 16))
    c2 = sliding_window_view(h1, (3, 3), axis=(1, 2)).transpose(0, 1, 2, 4, 5, 3).reshape(B * 100, 144)
    h2 = pool(np.maximum(c2 @ W2 + b2, 0).reshape(B, 10, 10, 32))
    z = np.maximum(h2.reshape(B, 800) @ W3 + b3, 0) @ W4 + b4
    z = z - z.max(1, keepdims=True)
    return z - np.log(np.exp(z).sum(1, keepdims=True))


def test_numpy_layers_converted_to_onnx_read_the_same(pictures):
    pytest.importorskip("torch", reason="the conversion exports with PyTorch: pip install -e 'skills/handwriting[build]'")
    rng = np.random.default_rng(0)
    shapes = [(25, 16), (16,), (144, 32), (32,), (800, 24), (24,), (24, 10), (10,)]
    layers = [rng.normal(0, np.sqrt(2.0 / s[0]) if len(s) == 2 else 0.1, s).astype(np.float32) for s in shapes]
    net = PictureNet.from_layers(layers)
    X = pictures[0][:8]
    assert net.hidden == 24
    np.testing.assert_allclose(net.predict_log_proba(X), _numpy_forward(layers, X), atol=1e-4)


def test_picture_net_fit_without_torch_names_the_build_extra(pictures, monkeypatch):
    # a missing library is a one-line instruction, not a traceback into torch
    monkeypatch.setitem(sys.modules, "torch", None)
    X, y = pictures
    with pytest.raises(ImportError, match=r"skills/handwriting\[build\]"):
        PictureNet(max_iter=1).fit(X, y)
