"""Recognising the knowledge model (the shape a demonstration wrote) as a digit.

* :func:`render_knowledge` - the knowledge model as a dilated black-on-white picture.
* :class:`TesseractRecogniser` - the paper's recogniser: Tesseract on 8 orientations.
* :class:`TemplateRecogniser` - beyond the paper: order of writing, DTW to templates.
* :class:`DigitReader` - beyond the paper: small networks on path, direction and picture features.
* :class:`PictureNet` - beyond the paper: a small convolutional network on the ink's picture (numpy).
* :class:`Recogniser` - all of them combined, calibrated, with a threshold (None: ask a person).
"""

from ._combined import (DEFAULT_CALIBRATION, Recognition, Recogniser, fit_threshold, load_calibration,
                        reliability, tess_channel_from_counts)
from ._cnn import PictureNet, ink_picture
from ._data import D4, Digit, apply_d4, distort, is_held_out, load_digits, stratified_sample
from ._features import N_POINTS, orient_features, path_features
from ._reader import (DEFAULT_READER, N_READER_FEATURES, DigitReader, jitter_strokes, reader_features,
                      warp_strokes)
from ._ink import MIN_INK_POINTS, ink_strokes, normalise_strokes, render_knowledge
from ._template import DEFAULT_TEMPLATES, NotFittedError, TemplateEvidence, TemplateRecogniser
from ._tesseract import TesseractReading, TesseractRecogniser, starts_at_edge

__all__ = [
    "D4", "DEFAULT_CALIBRATION", "DEFAULT_READER", "DEFAULT_TEMPLATES", "Digit", "DigitReader", "MIN_INK_POINTS",
    "N_POINTS", "N_READER_FEATURES", "NotFittedError", "PictureNet", "Recognition", "Recogniser", "TemplateEvidence",
    "TemplateRecogniser", "TesseractReading", "TesseractRecogniser", "apply_d4", "distort", "fit_threshold",
    "ink_picture", "ink_strokes", "is_held_out", "jitter_strokes", "load_calibration", "load_digits", "normalise_strokes",
    "orient_features", "path_features", "reader_features", "reliability", "render_knowledge", "starts_at_edge",
    "stratified_sample", "tess_channel_from_counts", "warp_strokes",
]
