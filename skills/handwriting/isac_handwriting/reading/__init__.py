"""What every reader of handwriting shares: the ink of a knowledge model and its pictures, the path and reader
features, the augmentation of strokes, the picture network, and the calibration helpers.

* :func:`ink_strokes`, :func:`normalise_strokes`, :func:`render_strokes`, :func:`render_knowledge` - the ink.
* :func:`path_features`, :func:`orient_features`, :func:`dtw_distances` - the order of writing.
* :func:`reader_features`, :func:`jitter_strokes`, :func:`warp_strokes` - what the readers read, and its jitter.
* :class:`PictureNet`, :func:`ink_picture` - a small convolutional network on the ink's picture (trained with
  PyTorch, the build extra; run from its ONNX file by OpenCV's ``cv2.dnn``).
* :data:`D4`, :func:`apply_d4`, :func:`distort` - orientations, and synthetic knowledge models.
* :func:`load_calibration`, :func:`fit_threshold`, :func:`reliability` - the arm calibration, thresholds,
  reliability diagrams.
* :func:`check_ranges` - the readers' declared parameter ranges, checked.
* :class:`MemoryReader` - a person's labelled models of long-term memory as prototypes in a reader's space, beside
  the general reading (issue 28).

Its names are loaded when first asked for (PEP 562): ``from isac_handwriting.reading import path_features``
imports numpy only, while the picture network brings OpenCV and scikit-learn (a teacher comparing paths in the
actuator's process needs none of them); PyTorch only a fit of the picture network does.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: each public name -> the module of this package that defines it
_WHERE = {
    "DEFAULT_CALIBRATION": "_calibration", "fit_threshold": "_calibration", "load_calibration": "_calibration",
    "reliability": "_calibration",
    "PictureNet": "_cnn", "ink_picture": "_reader_features",
    "D4": "_d4", "apply_d4": "_d4", "distort": "_d4",
    "N_POINTS": "_features", "dtw_distances": "_features", "orient_features": "_features",
    "path_features": "_features",
    "DISAGREE_VOTE": "_memory", "MEMORY_ARRAYS": "_memory", "MemoryReader": "_memory", "MemoryReading": "_memory",
    "MIN_INK_POINTS": "_ink", "ink_strokes": "_ink", "normalise_strokes": "_ink", "render_knowledge": "_ink",
    "render_strokes": "_ink",
    "check_ranges": "_params",
    "N_READER_FEATURES": "_reader_features", "VIEWS": "_reader_features", "jitter_strokes": "_reader_features",
    "reader_features": "_reader_features", "warp_strokes": "_reader_features",
}

if TYPE_CHECKING:
    from ._calibration import DEFAULT_CALIBRATION, fit_threshold, load_calibration, reliability
    from ._cnn import PictureNet
    from ._d4 import D4, apply_d4, distort
    from ._features import N_POINTS, dtw_distances, orient_features, path_features
    from ._memory import DISAGREE_VOTE, MEMORY_ARRAYS, MemoryReader, MemoryReading
    from ._ink import MIN_INK_POINTS, ink_strokes, normalise_strokes, render_knowledge, render_strokes
    from ._params import check_ranges
    from ._reader_features import N_READER_FEATURES, VIEWS, ink_picture, jitter_strokes, reader_features, warp_strokes


__all__ = [
    "D4", "DEFAULT_CALIBRATION", "DISAGREE_VOTE", "MEMORY_ARRAYS", "MIN_INK_POINTS", "MemoryReader", "MemoryReading", "N_POINTS", "N_READER_FEATURES", "PictureNet", "VIEWS", "apply_d4",
    "check_ranges", "distort", "dtw_distances", "fit_threshold", "ink_picture", "ink_strokes", "jitter_strokes",
    "load_calibration", "normalise_strokes", "orient_features", "path_features", "reader_features", "reliability",
    "render_knowledge", "render_strokes", "warp_strokes",
]


def __getattr__(name: str) -> Any:
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{where}", __name__), name)
    globals()[name] = value  # asked once
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
