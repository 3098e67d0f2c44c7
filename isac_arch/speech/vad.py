"""Voice activity detection: cut utterances from a stream of 16 kHz PCM.

An energy detector against a tracked noise floor, in the band where speech is (250-4000 Hz): WebRTC's
detector (pocketsphinx's ``Endpointer``) takes white noise at 10 dB SNR for speech that never ends, this one
follows the floor up and down. A frame is speech when its band energy stands ``threshold_db`` over the floor;
an utterance starts when most of ``start_s`` is speech and ends after ``hangover_s`` of (mostly) non-speech;
``preroll_s`` before its start and the hangover after it are kept, as the recogniser wants some silence
around the words. With ``draft_s`` (the speech agent's: 0.2 s), that far into the hangover a *draft* of the
utterance is given out (``draft=True``: what has come so far), so the recogniser can start on it while the
hangover runs: if no speech comes before the end, the draft's hypothesis is the utterance's (decoded with
0.2 s of the 0.5 s of silence after the words, it read as many commands right on the development seeds:
90.7 % both).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

__all__ = ["Utterance", "UtteranceCutter"]

_FRAME = 480  # 30 ms at 16 kHz


@dataclass
class Utterance:
    """Speech cut from a stream: its samples (with the silence kept around them) and where it was."""

    pcm: np.ndarray
    start_s: float  # of the speech, in the stream's time
    end_s: float
    #: the stream ended before the speech did (``end`` of the stream closed it)
    truncated: bool = False
    snr_db: float = float("nan")
    #: where in the stream (s) the end was detected: the hangover after ``end_s``, or the stream's end
    closed_s: float = float("nan")
    #: a draft: the utterance so far, ``draft_s`` into its hangover (its end may still move on)
    draft: bool = False


class UtteranceCutter:
    """Feed it chunks (:meth:`push`); it gives back each finished utterance."""

    def __init__(self, rate: int = 16000, *, threshold_db: float = 3.0, start_s: float = 0.12,
                 hangover_s: float = 0.5, preroll_s: float = 0.3, min_speech_s: float = 0.2,
                 max_utterance_s: float = 15.0, draft_s: float | None = None):
        if rate != 16000:
            raise ValueError("the cutter takes 16 kHz audio (isac_arch.speech.audio resamples)")
        self.rate = rate
        self.threshold_db = threshold_db
        self.n_start = max(1, round(start_s * rate / _FRAME))
        self.n_end = max(1, round(hangover_s * rate / _FRAME))
        self.n_pre = max(1, round(preroll_s * rate / _FRAME))
        self.min_frames = max(1, round(min_speech_s * rate / _FRAME))
        self.max_frames = round(max_utterance_s * rate / _FRAME)
        self.n_draft = None if draft_s is None or draft_s >= hangover_s else max(1, round(draft_s * rate / _FRAME))
        self._drafted = -1  # the speech frame the last draft ended at
        win = np.hanning(_FRAME)
        f = np.fft.rfftfreq(_FRAME, 1.0 / rate)
        self._win, self._band = win, (f >= 250) & (f <= 4000)
        self._tail = np.zeros(0, np.int16)
        self._floor: float | None = None
        self._hist: deque[tuple[np.ndarray, bool, float]] = deque(maxlen=self.n_pre + self.n_start)
        self._recent: deque[bool] = deque(maxlen=max(self.n_start, self.n_end))
        self._utt: list[np.ndarray] | None = None
        self._utt_e: list[float] = []
        self._utt_start = 0
        self._speech_frames = 0
        self._last_speech = 0
        self._frame_no = 0

    @property
    def in_speech(self) -> bool:
        return self._utt is not None

    def _energy_db(self, fr: np.ndarray) -> float:
        spec = np.abs(np.fft.rfft(fr.astype(np.float64) * self._win)) ** 2
        return float(10.0 * np.log10(spec[self._band].sum() + 1.0))

    def push(self, pcm: np.ndarray) -> list[Utterance]:
        """Take the next samples; return the utterances that ended in them."""
        x = np.r_[self._tail, np.asarray(pcm, dtype=np.int16)]
        n = len(x) // _FRAME * _FRAME
        self._tail = x[n:]
        out = []
        for i in range(0, n, _FRAME):
            u = self._frame(x[i:i + _FRAME])
            if u is not None:
                out.append(u)
        return out

    def end(self) -> list[Utterance]:
        """The stream ended: an utterance still open ends here."""
        out = []
        if self._utt is not None:
            if len(self._tail):
                self._utt.append(self._tail)
            u = self._close(truncated=True)
            if u is not None:
                out.append(u)
        self._tail = np.zeros(0, np.int16)
        return out

    def _frame(self, fr: np.ndarray) -> Utterance | None:
        self._frame_no += 1
        e = self._energy_db(fr)
        if self._floor is None:
            self._floor = e
        speech = e > self._floor + self.threshold_db
        # the floor follows quiet frames down at once and rises slowly (about 3 dB a second) through speech
        if e < self._floor:
            self._floor = 0.5 * self._floor + 0.5 * e
        elif not speech or self._utt is None:
            self._floor += min(e - self._floor, 0.1)
        self._recent.append(speech)
        if self._utt is None:
            self._hist.append((fr, speech, e))
            last = list(self._recent)[-self.n_start:]
            if len(last) == self.n_start and sum(last) >= 0.6 * self.n_start:
                self._utt = [f for f, _, _ in self._hist]
                self._utt_e = [x for _, _, x in self._hist]
                self._utt_start = self._frame_no - self.n_start
                self._speech_frames = sum(last)
                self._last_speech = self._frame_no
                self._hist.clear()
            return None
        self._utt.append(fr)
        self._utt_e.append(e)
        if speech:
            self._speech_frames += 1
            self._last_speech = self._frame_no
        quiet = list(self._recent)[-self.n_end:]
        if (len(quiet) == self.n_end and sum(quiet) <= 0.1 * self.n_end) or len(self._utt) >= self.max_frames:
            return self._close(truncated=len(self._utt) >= self.max_frames)
        if self.n_draft is not None and self._drafted != self._last_speech \
                and self._frame_no - self._last_speech >= self.n_draft and self._speech_frames >= self.min_frames:
            self._drafted = self._last_speech
            return self._utterance(draft=True)
        return None

    def _utterance(self, *, draft: bool = False, truncated: bool = False) -> Utterance:
        assert self._utt is not None
        fs = _FRAME / self.rate
        energies = np.asarray(self._utt_e)
        floor = self._floor if self._floor is not None else float(energies.min())
        loud = float(np.percentile(energies, 90))
        # band SNR of the loud part over the floor: what the recogniser had to work with
        snr = 10.0 * np.log10(max(10 ** ((loud - floor) / 10.0) - 1.0, 1e-3))
        return Utterance(pcm=np.concatenate(self._utt), start_s=self._utt_start * fs, end_s=self._last_speech * fs,
                         truncated=truncated, snr_db=float(snr), closed_s=self._frame_no * fs, draft=draft)

    def _close(self, truncated: bool) -> Utterance | None:
        assert self._utt is not None
        u = self._utterance(truncated=truncated) if self._speech_frames >= self.min_frames else None
        self._utt, self._utt_e = None, []  # a click or a cough (too little speech): not an utterance
        self._recent.clear()
        return u
