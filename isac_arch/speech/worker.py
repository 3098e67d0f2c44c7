"""The recogniser in a process of its own, so that decoding never holds up the speech agent's loop.

pocketsphinx keeps Python's interpreter lock while it searches (0.1-0.5 s an utterance), so a thread would
not do: the agent's loop would wait for the lock as long as for the decode. Fed in small blocks, the
decoder lets the lock go between them, but then its cepstral mean is a running one, not the utterance's
own, and it hears less right (a real recording, "ten of clubs", became "five ten of clubs"). In a child
process the decoder is exactly the one that was measured, and it runs beside the agent's loop on another
core.

:class:`DecoderProcess` starts the child (multiprocessing's spawn: nothing of the agent's state is
inherited), which builds a :class:`~isac_arch.speech.decoder.Recogniser` for the lexicon (its meaning of a
text given by the agent, ``meaning_of``: a module-level function, sent by name) and answers jobs
over a pipe, one at a time in the order they came. A thread of the parent waits on the pipe (waiting
releases the lock) and hands each result to ``deliver``, which the agent points at its own inbox, so the
result is taken on the agent's loop like any message. The child ends when the pipe closes: with the agent,
however the agent ends.
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import threading
from typing import Any, Callable

__all__ = ["DecoderProcess", "DecoderExited"]

#: what the child may be asked: the recogniser's methods for one utterance, with their positional arguments
_OPS: dict[str, Callable[..., Any]] = {
    "recognise": lambda rec, pcm, snr_db, second_below: rec.recognise(pcm, snr_db, second_below=second_below),
    "more": lambda rec, pcm, known: rec.more(pcm, known),
}


class DecoderExited(RuntimeError):
    """The decoder's process is gone (killed, or out of memory): its jobs are answered with this."""


def _serve(conn: Any, lexicon: dict[str, Any], pronunciations: dict[str, str],
           meaning_of: Callable[[dict[str, Any]], Callable[[str], Any]]) -> None:
    try:
        from .decoder import Recogniser

        rec = Recogniser(lexicon, meaning=meaning_of(lexicon), pronunciations=pronunciations)
        g = rec.grammar
        conn.send(("ready", {"unheard": dict(g.unheard), "skills": list(g.skills), "words": sorted(g.words)}))
    except Exception as exc:  # a bad pronunciation, a broken model: said once, in the parent
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):  # the agent is gone
            return
        if job is None:
            return
        jid, op, args = job
        try:
            if op not in _OPS:
                raise ValueError(f"the decoder has no operation {op!r}")
            conn.send((jid, _OPS[op](rec, *args), None))
        except Exception as exc:
            conn.send((jid, None, f"{type(exc).__name__}: {exc}"))


class DecoderProcess:
    """A recogniser in a child process. :meth:`submit` from the agent's loop; ``deliver(then, value,
    exception)`` is called on a thread of this object when a job is done (the agent puts it in its inbox).
    ``meaning_of(lexicon)`` is the recogniser's ``meaning`` (``text -> what it would make the robot do``),
    built in the child: a module-level function, as the spawn pickles it by name."""

    def __init__(self, lexicon: dict[str, Any], pronunciations: dict[str, str],
                 deliver: Callable[[Callable[[Any, BaseException | None], None], Any, BaseException | None], None],
                 *, meaning_of: Callable[[dict[str, Any]], Callable[[str], Any]], start_timeout_s: float = 120.0):
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, lexicon, dict(pronunciations), meaning_of),
                                 name="isac-speech-decoder", daemon=True)
        self._proc.start()
        child.close()
        if not self._conn.poll(start_timeout_s):
            self._proc.kill()
            raise RuntimeError(f"the decoder process did not start within {start_timeout_s:g} s")
        try:
            kind, info = self._conn.recv()
        except EOFError:
            raise RuntimeError(f"the decoder process exited as it started (exit code {self._proc.exitcode})") from None
        if kind != "ready":
            self._proc.join(5.0)
            raise RuntimeError(f"the decoder could not be built: {info}")
        #: the grammar the child built: unheard words, skills, words
        self.grammar = info
        self.pid = self._proc.pid
        self._deliver = deliver
        self._ids = itertools.count()
        self._then: dict[int, Callable[[Any, BaseException | None], None]] = {}
        self.alive = True
        self._reader = threading.Thread(target=self._read, name="speech-decoder-results", daemon=True)
        self._reader.start()

    def submit(self, op: str, args: tuple[Any, ...], then: Callable[[Any, BaseException | None], None]) -> None:
        """Ask the child ``op(*args)``; ``then(result, exception)`` comes through ``deliver``. Never blocks
        for the decode (the pipe takes a few hundred kB of sound at once)."""
        jid = next(self._ids)
        self._then[jid] = then
        try:
            if not self.alive:
                raise DecoderExited("the decoder process has exited")
            self._conn.send((jid, op, args))
        except (OSError, ValueError, DecoderExited) as exc:
            self._then.pop(jid, None)
            self._deliver(then, None, exc if isinstance(exc, DecoderExited) else DecoderExited(str(exc)))

    def _read(self) -> None:
        while True:
            try:
                jid, value, err = self._conn.recv()
            except (EOFError, OSError):
                break
            then = self._then.pop(jid, None)
            if then is not None:
                self._deliver(then, value, RuntimeError(err) if err else None)
        self.alive = False
        code = self._proc.exitcode
        for jid in list(self._then):
            then = self._then.pop(jid, None)
            if then is not None:
                self._deliver(then, None, DecoderExited(f"the decoder process exited (exit code {code})"))

    def close(self) -> None:
        try:
            self._conn.send(None)
        except (OSError, ValueError):
            pass
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5.0)
        self._conn.close()
