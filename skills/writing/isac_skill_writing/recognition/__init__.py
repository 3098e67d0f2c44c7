"""Recognising the knowledge model (the shape a demonstration wrote) as a digit.

* :class:`TesseractRecogniser` - the paper's recogniser: Tesseract on 8 orientations.
* :class:`TemplateRecogniser` - beyond the paper: order of writing, DTW to templates.
* :class:`DigitReader` - beyond the paper: small networks on the reader features of the ink.
* :class:`Recogniser` - all of them combined, calibrated, with a threshold (None: ask a person).
* :class:`MemoryReader` - the person's own labelled models of long-term memory beside them (issue 28).

What they share with every reader of handwriting (the ink, its pictures and features, the picture network, the
arm calibration) is the library's: :mod:`isac_handwriting.reading`.
"""

from ._combined import Recognition, Recogniser, fit_combination, tess_channel_from_counts
from ._digit_reader import DEFAULT_READER, DigitReader
from ._memory import MEMORY_SPACES, MemoryReader, MemoryReading
from ._template import DEFAULT_TEMPLATES, NotFittedError, TemplateEvidence, TemplateRecogniser
from ._tesseract import TesseractReading, TesseractRecogniser, starts_at_edge

__all__ = [
    "DEFAULT_READER", "DEFAULT_TEMPLATES", "DigitReader", "MEMORY_SPACES", "MemoryReader", "MemoryReading",
    "NotFittedError", "Recognition", "Recogniser",
    "TemplateEvidence", "TemplateRecogniser", "TesseractReading", "TesseractRecogniser", "fit_combination",
    "starts_at_edge", "tess_channel_from_counts",
]
