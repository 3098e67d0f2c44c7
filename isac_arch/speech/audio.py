"""Sound in: WAV files and streams at any rate, resampled to the recogniser's 16 kHz mono 16-bit PCM.

A WAV stream (a named pipe, ``sox ... -t wav -``, stdin) is read as it comes: its header first, then frames
in chunks, so an utterance is decoded while the stream goes on. A microphone is ``arecord`` (ALSA), where
one exists.
"""

from __future__ import annotations

import io
import shutil
import subprocess
import wave
from fractions import Fraction
from pathlib import Path
from typing import BinaryIO, Iterator

import numpy as np

__all__ = ["RATE", "AudioError", "StreamResampler", "read_wav", "resample", "to_pcm16", "wav_chunks", "wav_bytes",
           "microphone", "noise_floor", "speech_and_noise_power"]

#: the acoustic model's sampling rate
RATE = 16000


class AudioError(ValueError):
    """Sound that cannot be taken: the message says what it was and what is wanted."""


def to_pcm16(x: np.ndarray) -> np.ndarray:
    """Float or integer samples as int16, clipped (a louder mix saturates, as a sound card would)."""
    x = np.asarray(x)
    if x.dtype == np.int16:
        return x
    if not np.all(np.isfinite(x)):
        raise AudioError("the sound has NaN or infinite samples")
    return np.clip(np.round(x), -32768, 32767).astype(np.int16)


def speech_and_noise_power(x: np.ndarray, frame: int = 160) -> tuple[float, float]:
    """The power of ``x``'s speech (the mean of its 10 ms frames within 40 dB of the loudest: pauses left out, as
    the benchmark's SNR is measured) and of its noise (the 10th percentile of the frames' power), in squared
    sample units."""
    x = np.asarray(x, dtype=np.float64)
    if len(x) < frame:
        return 0.0, 0.0
    e = (x[: len(x) // frame * frame].reshape(-1, frame) ** 2).mean(axis=1)
    loud = e[e > e.max() * 1e-4]
    return (float(loud.mean()) if len(loud) else 0.0), float(np.percentile(e, 10))


def noise_floor(x: np.ndarray, snr_db: float, *, seed: int = 0) -> np.ndarray:
    """``x`` (int16) with white noise added so that it is no cleaner than ``snr_db`` over its speech's power;
    nothing is added to sound already that noisy. The noise is the same for the same sound (``seed``).

    Why: a recording always has a noise floor (the room, the microphone), 20-50 dB under the voice, and the
    acoustic model only knows speech over one. A synthesiser's clean output has none: exact zeros in its pauses
    and, within its words, spectral valleys 60-90 dB deep that no recorded voice has; their log mel energies lie
    far outside what the model was trained on (espeak-ng's "write four" was heard "cancel", docs/speech.md)."""
    x = np.asarray(x, dtype=np.int16)
    speech, noise = speech_and_noise_power(x)
    add = speech / 10.0 ** (snr_db / 10.0) - noise
    if not speech > 0 or add <= 0:
        return x
    n = np.random.default_rng(seed).normal(0.0, np.sqrt(add), len(x))
    return to_pcm16(x.astype(np.float64) + n)


def resample(x: np.ndarray, rate: int, to: int = RATE) -> np.ndarray:
    """``x`` (mono, any dtype) from ``rate`` to ``to`` Hz by polyphase filtering, as int16."""
    if rate == to:
        return to_pcm16(x)
    from scipy.signal import resample_poly

    f = Fraction(to, int(rate)).limit_denominator(1000)
    return to_pcm16(resample_poly(np.asarray(x, dtype=np.float64), f.numerator, f.denominator))


def _frames(raw: bytes, width: int, channels: int) -> np.ndarray:
    if width == 1:  # WAV's 8-bit PCM is unsigned
        x = (np.frombuffer(raw, np.uint8).astype(np.float64) - 128.0) * 256.0
    elif width == 2:
        x = np.frombuffer(raw, "<i2").astype(np.float64)
    elif width == 3:
        b = np.frombuffer(raw[: len(raw) // 3 * 3], np.uint8).reshape(-1, 3)
        v = (b[:, 0].astype(np.int32) | (b[:, 1].astype(np.int32) << 8) | (b[:, 2].astype(np.int32) << 16))
        x = np.where(v >= 1 << 23, v - (1 << 24), v).astype(np.float64) / 256.0
    elif width == 4:
        x = np.frombuffer(raw, "<i4").astype(np.float64) / 65536.0
    else:
        raise AudioError(f"{8 * width}-bit samples are not PCM this reader takes: use 8, 16, 24 or 32-bit PCM")
    n = len(x) // channels * channels
    return x[:n].reshape(-1, channels).mean(axis=1) if channels > 1 else x[:n]


def _open(src: str | Path | BinaryIO) -> tuple[wave.Wave_read, str]:
    name = str(src) if isinstance(src, (str, Path)) else getattr(src, "name", "<stream>")
    try:
        return wave.open(str(src) if isinstance(src, (str, Path)) else src, "rb"), name
    except FileNotFoundError:
        raise AudioError(f"{name}: no such file") from None
    except IsADirectoryError:
        raise AudioError(f"{name} is a folder, not a WAV file") from None
    except (wave.Error, EOFError) as exc:
        raise AudioError(f"{name} is not a PCM WAV file ({exc}): convert it, e.g. "
                         f"`sox IN.mp3 -r 16000 -c 1 -b 16 OUT.wav`") from None


def read_wav(src: str | Path | BinaryIO) -> np.ndarray:
    """The whole of a PCM WAV (any rate, any channel count, 8-32 bit) as 16 kHz mono int16."""
    w, name = _open(src)
    with w:
        rate, width, ch = w.getframerate(), w.getsampwidth(), w.getnchannels()
        if not 1000 <= rate <= 384000:
            raise AudioError(f"{name}: a sampling rate of {rate} Hz is not sound")
        x = _frames(w.readframes(w.getnframes()), width, ch)
    return resample(x, rate)


def wav_chunks(src: str | Path | BinaryIO, chunk_s: float = 0.1) -> Iterator[np.ndarray]:
    """A WAV file or stream in chunks of ``chunk_s`` seconds, each 16 kHz mono int16, as they are read.

    A stream's header may give no length (``sox ... -t wav -`` writes a huge one): frames are read until the
    stream ends."""
    w, name = _open(src)
    with w:
        rate, width, ch = w.getframerate(), w.getsampwidth(), w.getnchannels()
        if not 1000 <= rate <= 384000:
            raise AudioError(f"{name}: a sampling rate of {rate} Hz is not sound")
        rs = StreamResampler(rate)
        n = max(1, int(rate * chunk_s))
        while True:
            try:
                raw = w.readframes(n)
            except (EOFError, wave.Error):
                raw = b""
            if not raw:
                break
            y = rs.push(_frames(raw, width, ch))
            if len(y):
                yield y
        y = rs.flush()
        if len(y):
            yield y


class StreamResampler:
    """Polyphase resampling of a stream block by block, without clicks at the block edges: each block is
    filtered with ``pad`` input samples of context on either side, and only its middle is given out."""

    def __init__(self, rate: int, to: int = RATE):
        self.rate, self.to = int(rate), to
        f = Fraction(to, self.rate).limit_denominator(1000)
        self.up, self.down = f.numerator, f.denominator
        self.pad = self.down * max(1, -(-self.rate // (50 * self.down)))  # >= 20 ms, whole filter periods
        self.buf = np.zeros(0)
        self.pos = 0  # the first input sample not given out yet

    def _out(self, a: int, b: int, w1: int) -> np.ndarray:
        from scipy.signal import resample_poly

        w0 = max(0, a - self.pad)
        y = resample_poly(self.buf[w0:w1], self.up, self.down)
        i = (a - w0) * self.up // self.down
        return to_pcm16(y[i:i + (b - a) * self.up // self.down])

    def push(self, x: np.ndarray) -> np.ndarray:
        if self.rate == self.to:
            return to_pcm16(x)
        self.buf = np.r_[self.buf, x]
        ready = (len(self.buf) - self.pad - self.pos) // self.down * self.down
        if ready <= 0:
            return np.zeros(0, np.int16)
        a, b = self.pos, self.pos + ready
        y = self._out(a, b, b + self.pad)
        self.pos = b
        if self.pos > 4 * self.pad:  # keep only the context still needed
            cut = self.pos - self.pad
            self.buf, self.pos = self.buf[cut:], self.pos - cut
        return y

    def flush(self) -> np.ndarray:
        if self.rate == self.to or self.pos >= len(self.buf):
            return np.zeros(0, np.int16)
        from scipy.signal import resample_poly

        w0 = max(0, self.pos - self.pad)
        y = resample_poly(self.buf[w0:], self.up, self.down)
        y = to_pcm16(y[(self.pos - w0) * self.up // self.down:])
        self.pos = len(self.buf)
        return y


def wav_bytes(x: np.ndarray, rate: int = RATE) -> bytes:
    """``x`` (int16 mono) as the bytes of a WAV file."""
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(to_pcm16(x).tobytes())
    return buf.getvalue()


def microphone(chunk_s: float = 0.1, device: str | None = None) -> Iterator[np.ndarray]:
    """The default ALSA capture device (``arecord``) at 16 kHz mono, in chunks, until it stops."""
    exe = shutil.which("arecord")
    if exe is None:
        raise AudioError("no microphone: arecord (alsa-utils) is not installed; give a WAV stream instead "
                         "(isac listen --wav FILE|-, or a named pipe)")
    cmd = [exe, "-q", "-t", "raw", "-f", "S16_LE", "-r", str(RATE), "-c", "1"] + (["-D", device] if device else [])
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    n = int(RATE * chunk_s) * 2
    try:
        assert proc.stdout is not None
        while True:
            raw = proc.stdout.read(n)
            if not raw:
                break
            yield np.frombuffer(raw[: len(raw) // 2 * 2], "<i2").copy()
        err = proc.stderr.read().decode(errors="replace").strip() if proc.stderr else ""
        if proc.wait() != 0:
            raise AudioError(f"no microphone: arecord says {err.splitlines()[-1] if err else 'nothing'}; "
                             "give a WAV stream instead (isac listen --wav FILE|-)")
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(5)
