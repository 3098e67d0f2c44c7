"""Sound to the group: a stream of ``percept.audio`` chunks, as ``isac say --audio`` and ``isac bench speech``
send it to the speech agent."""

from __future__ import annotations

import time
from typing import Any, Iterator

import numpy as np

from ..blackboard import Blackboard
from ..messages import AudioChunk, NdArray
from .audio import RATE

__all__ = ["chunks_of", "send_audio"]


def chunks_of(pcm: np.ndarray, chunk_s: float = 0.1) -> Iterator[np.ndarray]:
    n = int(RATE * chunk_s)
    for i in range(0, len(pcm), n):
        yield pcm[i:i + n]


def send_audio(bb: Blackboard, chunks: Iterator[np.ndarray], *, stream: str, request_id: str | None,
               pace: float | None = None, on_chunk: Any = None) -> int:
    """Publish ``chunks`` (16 kHz int16) on ``percept.audio`` as one stream, closed by an ``end`` chunk even
    when the source fails or Ctrl-C stops it. ``pace``: at that many times real time (a chunk goes when its
    last sample would have been spoken; None: as fast as they come). ``on_chunk(seq, first_sample, n, t)``
    after each publish. Returns the number of samples sent."""
    key = bb.key("percept.audio")
    seq, offset = 0, 0
    t0 = time.monotonic()
    last: np.ndarray | None = None

    def put(c: np.ndarray, end: bool) -> None:
        nonlocal seq, offset
        if pace:
            wait = t0 + (offset + len(c)) / RATE / pace - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        bb.publish(key, AudioChunk(stream=stream, seq=seq, samples=NdArray.from_numpy(c), end=end,
                                   request_id=request_id))
        if on_chunk is not None:
            on_chunk(seq, offset, len(c), time.time())
        seq += 1
        offset += len(c)

    try:
        for c in chunks:  # one behind: the last chunk is the one that says the stream ends
            if last is not None:
                put(last, False)
            last = np.asarray(c, dtype=np.int16)
    finally:
        put(last if last is not None else np.zeros(0, np.int16), True)
    return offset
