"""`isac memory export` pictures say what they are (issue 27): the entry's id, skill, label and confidence under
each, read back here by Tesseract; the stored bytes are still written as they were."""

from __future__ import annotations

import cv2
import numpy as np
import pytesseract

from isac_arch.cli.memory import _caption, _labelled_png


def _png(img: np.ndarray) -> bytes:
    ok, out = cv2.imencode(".png", img)
    assert ok
    return out.tobytes()


ENTRY = {"id": "proc-000042", "kind": "behaviour_model", "skill": "writing", "label": "6", "status": "labelled",
         "meta": {"confidence": 0.973}}


def test_caption_names_the_entry_its_label_and_confidence():
    lines = _caption(ENTRY, "png_knowledge")
    assert lines == ["proc-000042  behaviour_model  skill writing", "label 6  confidence 0.97  labelled",
                     "png_knowledge"]
    # an unlabelled episode without a confidence says so
    assert _caption({"id": "ep-000001", "kind": "demonstration", "skill": None, "label": None, "meta": {}},
                    "figure_x")[1].startswith("label (none)  confidence -")


def test_labelled_picture_carries_the_caption_under_the_picture():
    pic = np.full((24, 32, 3), 255, np.uint8)
    cv2.line(pic, (4, 4), (28, 20), (0, 0, 0), 2)
    out = cv2.imdecode(np.frombuffer(_labelled_png(_png(pic), ENTRY, "png_knowledge"), np.uint8), cv2.IMREAD_COLOR)
    assert out.shape[1] >= 320 and out.shape[0] > 320 * 24 // 32  # scaled up, a band below
    # the picture itself is on top, scaled (nearest: its pixels kept)
    k = out.shape[1] // 32
    assert np.array_equal(out[: 24 * k: k, :: k][:24, :32], pic)
    text = pytesseract.image_to_string(cv2.resize(out[24 * k:], None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC))
    assert "proc-000042" in text and "confidence 0.97" in text and "png_knowledge" in text, text
    assert _labelled_png(b"not a png", ENTRY, "png_x") is None
