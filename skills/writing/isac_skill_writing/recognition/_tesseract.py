"""The paper's recogniser: Tesseract on the 8 orientations of the knowledge picture.

As in the paper, the knowledge model is drawn as a picture, dilated, and read by Tesseract
after the words "This is" (the prefix gives the LSTM a line of ordinary text to read, so a
lone mark is read as a character of that line). Because the embedding's orientation is one of
8, all 8 pictures (rotations 0/90/180/270 and the same after a horizontal flip) are read and
the readings vote. A 6 and a 9 are the same picture under a half turn, so a reading of either
is decided by where the writing starts: a 6 starts at the end of its stem, near the edge of
the ink, a 9 starts on its loop.

Batching: one Tesseract call costs a process start and a model load (~100 ms), so all
pictures (8 per demonstration, or 8 x many) are tiled as the lines of one page image and read
in one call; words are assigned back to pictures by the vertical centre of their boxes.

Whitelist: with ``tessedit_char_whitelist=0123456789`` the prefix letters cannot be output
and Tesseract returns each line as one word holding only the digit (or nothing), spanning the
line; that is why lines are found by the vertical position of the word, not by splitting on
"This is". On 40 upright held-out digits it read 21 right against 19 without the whitelist
(where the digit has to be parsed out of "This is ..." and letter readings such as "S" for 5
are lost anyway).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np
import pytesseract

from isac_handwriting.reading import D4, ink_strokes, normalise_strokes, path_features, render_strokes

__all__ = ["TesseractReading", "TesseractRecogniser", "starts_at_edge"]


@dataclass
class TesseractReading:
    """What Tesseract made of one knowledge model.

    Attributes
    ----------
    readings : list of 8 (str or None)
        Character read in each orientation (``D4`` order), after the 6/9 rule; None if nothing.
    raw : list of 8 str
        Tesseract's text per picture, before the 6/9 rule.
    label : str or None
        The vote's winner (None if no picture was read as a digit).
    confidence : float
        Share of the 8 pictures that voted for ``label``, in [0, 1].
    votes : array of shape (10,)
        Votes per digit.
    seconds : float
        Wall time of the Tesseract call for this model (shared calls divided evenly).
    """

    readings: list[str | None]
    raw: list[str]
    label: str | None
    confidence: float
    votes: np.ndarray = field(repr=False)
    seconds: float = 0.0


def starts_at_edge(strokes: list[np.ndarray]) -> bool:
    """True if the writing starts nearer the edge of the ink than it ends (a 6, not a 9).

    A 6 starts at the free end of its stem and ends on its loop; a 9 starts on its loop and
    ends at the free end of its stem. Distance from the centroid of the ink (by arc length,
    so the loop, which holds most of the ink, pulls it to itself), the same in all 8
    orientations, tells the two ends apart: right for 98.5 % of the 1,894 6s and 9s of the
    shared data (81 % with the bounding-box centre instead).
    """
    f = path_features(strokes, 64)
    ink = f[f[:, 4] == 0, :2]
    c = ink.mean(0) if len(ink) else f[:, :2].mean(0)
    return float(np.linalg.norm(f[0, :2] - c)) > float(np.linalg.norm(f[-1, :2] - c))


class TesseractRecogniser:
    """Tesseract on the 8 orientations of the knowledge picture, with a vote.

    Parameters
    ----------
    size : int
        Side of each digit picture in pixels (about the height of the prefix's letters).
    dilate : int
        Dilation radius of the ink in pixels (the paper dilates before recognition).
    prefix : str
        Text drawn left of each picture.
    whitelist : str
        Characters Tesseract may output ("" for no whitelist).
    psm : int
        Tesseract page segmentation mode (6: a uniform block of text lines).
    """

    def __init__(self, *, size: int = 40, dilate: int = 1, prefix: str = "This is",
                 whitelist: str = "0123456789", psm: int = 6) -> None:
        self.size = size
        self.dilate = dilate
        self.prefix = prefix
        self.whitelist = whitelist
        self.psm = psm

    # -- pictures ---------------------------------------------------------------------------
    def pictures(self, Y: np.ndarray, pen_down: np.ndarray) -> list[np.ndarray]:
        """The 8 oriented knowledge pictures, each uint8 of shape (size, size)."""
        strokes = normalise_strokes(ink_strokes(Y, pen_down))
        return [render_strokes([st @ D4[k].T for st in strokes], size=self.size, margin=2,
                               thickness=2, dilate=self.dilate) for k in range(8)]

    def _line(self, img: np.ndarray) -> np.ndarray:
        h = self.size + 20
        pre = np.full((h, 22 * len(self.prefix) + 10), 255, np.uint8)
        cv2.putText(pre, self.prefix, (6, 10 + self.size - 4), cv2.FONT_HERSHEY_SIMPLEX,
                    self.size / 40.0, 0, 2, cv2.LINE_AA)
        return np.hstack([pre, np.pad(img, ((10, 10), (10, 30)), constant_values=255)])

    def page(self, images: list[np.ndarray]) -> np.ndarray:
        """Tile pictures as lines of one page ("This is <picture>" per line)."""
        return np.vstack([self._line(im) for im in images])

    def read_pictures(self, images: list[np.ndarray]) -> list[str]:
        """Read many pictures in ONE Tesseract call.

        Parameters
        ----------
        images : list of uint8 arrays of shape (size, size)

        Returns
        -------
        texts : list of str, one per picture ("" where nothing was read)
        """
        if not images:
            return []
        page = self.page(images)
        line_h = self.size + 20
        prefix_w = 22 * len(self.prefix) + 10
        cfg = f"--psm {self.psm}"
        if self.whitelist:
            cfg += f" -c tessedit_char_whitelist={self.whitelist}"
        data = pytesseract.image_to_data(page, config=cfg, output_type=pytesseract.Output.DICT)
        texts = [""] * len(images)
        for txt, left, top, w, h in zip(data["text"], data["left"], data["top"],
                                        data["width"], data["height"]):
            txt = txt.strip()
            if not txt:
                continue
            # without a whitelist the prefix is read as words of its own: skip them
            if not self.whitelist and left + w / 2 < prefix_w:
                continue
            row = int((top + h / 2) // line_h)
            if 0 <= row < len(images):
                texts[row] += "".join(ch for ch in txt if ch.isdigit())
        return texts

    # -- recognition ------------------------------------------------------------------------
    def _vote(self, texts: list[str], strokes: list[np.ndarray], seconds: float
              ) -> TesseractReading:
        edge = starts_at_edge(strokes)
        readings: list[str | None] = []
        votes = np.zeros(10)
        for t in texts:
            # a line read as several digits is not a single digit: take the last, which
            # is the one nearest the picture's centre in the line's reading order
            r = t[-1] if t else None
            if r in ("6", "9"):
                r = "6" if edge else "9"
            readings.append(r)
            if r is not None:
                votes[int(r)] += 1
        label = str(int(votes.argmax())) if votes.any() else None
        conf = float(votes.max() / 8.0)
        return TesseractReading(readings=readings, raw=list(texts), label=label,
                                confidence=conf, votes=votes, seconds=seconds)

    def recognise(self, Y: np.ndarray, pen_down: np.ndarray) -> TesseractReading:
        """Read one knowledge model: 8 pictures in one Tesseract call, then vote."""
        return self.recognise_many([(Y, pen_down)])[0]

    def recognise_many(self, models: list[tuple[np.ndarray, np.ndarray]]
                       ) -> list[TesseractReading]:
        """Read many knowledge models with one Tesseract call (8 lines per model)."""
        strokes = [ink_strokes(Y, p) for Y, p in models]
        images = [im for Y, p in models for im in self.pictures(Y, p)]
        t0 = time.perf_counter()
        texts = self.read_pictures(images)
        dt = (time.perf_counter() - t0) / max(len(models), 1)
        return [self._vote(texts[8 * i:8 * i + 8], strokes[i], dt) for i in range(len(models))]
