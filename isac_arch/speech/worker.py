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

The child is started by the first job (:meth:`DecoderProcess.submit`), or by :meth:`DecoderProcess.start`,
never blocking the caller: a group that is never spoken to carries no decoder (its process was 55-85 MB with
two listeners, a quarter of the group at rest). Jobs given before it is ready wait in the parent and go to it, in order, once
it is; the reader thread waits for that (at most ``start_timeout_s``, then every waiting job is answered
with :class:`DecoderExited`), and says what the decoder hears through ``on_ready``.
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
    """A recogniser in a child process, started by the first job. :meth:`submit` from the agent's loop;
    ``deliver(then, value, exception)`` is called on a thread of this object when a job is done (the agent
    puts it in its inbox). ``meaning_of(lexicon)`` is the recogniser's ``meaning`` (``text -> what it would
    make the robot do``), built in the child: a module-level function, as the spawn pickles it by name.
    ``on_ready(grammar, error)``, on the same thread, once the child is built (``grammar``: its unheard
    words, skills and words) or could not be (``error``: why, one line)."""

    def __init__(self, lexicon: dict[str, Any], pronunciations: dict[str, str],
                 deliver: Callable[[Callable[[Any, BaseException | None], None], Any, BaseException | None], None],
                 *, meaning_of: Callable[[dict[str, Any]], Callable[[str], Any]], start_timeout_s: float = 120.0,
                 on_ready: Callable[[dict[str, Any] | None, str | None], None] | None = None):
        self._args = (lexicon, dict(pronunciations), meaning_of)
        self._deliver = deliver
        self._on_ready = on_ready
        self._start_timeout_s = start_timeout_s
        self._ids = itertools.count()
        self._then: dict[int, Callable[[Any, BaseException | None], None]] = {}
        self._lock = threading.Lock()  # the waiting jobs and the ready flag: the loop's thread and the reader's
        self._waiting: list[tuple[int, str, tuple[Any, ...]]] = []
        self._ready = False
        self._proc: Any = None
        self._conn: Any = None
        #: the grammar the child built (unheard words, skills, words); None until it is ready
        self.grammar: dict[str, Any] | None = None
        #: why the decoder could not be built (a bad pronunciation, a broken model): every job is answered
        #: with it; a restart would not mend it
        self.failed: str | None = None
        self.pid: int | None = None
        self.alive = True

    @property
    def started(self) -> bool:
        return self._proc is not None

    def start(self) -> None:
        """Spawn the child, if not yet (returns at once: the reader thread waits for it to be ready)."""
        if self._proc is not None:
            return
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, *self._args), name="isac-speech-decoder", daemon=True)
        self._proc.start()
        child.close()
        self.pid = self._proc.pid
        threading.Thread(target=self._read, name="speech-decoder-results", daemon=True).start()

    def submit(self, op: str, args: tuple[Any, ...], then: Callable[[Any, BaseException | None], None]) -> None:
        """Ask the child ``op(*args)``; ``then(result, exception)`` comes through ``deliver``. Never blocks
        for the decode, nor for the child's start (the pipe takes a few hundred kB of sound at once)."""
        self.start()
        jid = next(self._ids)
        self._then[jid] = then
        with self._lock:
            if self.alive and not self._ready:
                self._waiting.append((jid, op, args))
                return
        self._send(jid, op, args)

    def _send(self, jid: int, op: str, args: tuple[Any, ...]) -> None:
        try:
            if self.failed is not None:
                raise RuntimeError(self.failed)
            if not self.alive:
                raise DecoderExited("the decoder process has exited")
            self._conn.send((jid, op, args))
        except (OSError, ValueError, RuntimeError) as exc:
            then = self._then.pop(jid, None)
            if then is not None:
                self._deliver(then, None, exc if isinstance(exc, RuntimeError) else DecoderExited(str(exc)))

    def _started(self) -> str | None:
        """Wait for the child's first word: None when it is ready, else why it is not."""
        if not self._conn.poll(self._start_timeout_s):
            self._proc.kill()
            return f"the decoder process did not start within {self._start_timeout_s:g} s"
        try:
            kind, info = self._conn.recv()
        except (EOFError, OSError):
            self._proc.join(5.0)
            return f"the decoder process exited as it started (exit code {self._proc.exitcode})"
        if kind != "ready":
            self._proc.join(5.0)
            self.failed = f"the decoder could not be built: {info}"
            return self.failed
        self.grammar = info
        return None

    def _read(self) -> None:
        why = self._started()
        if self._on_ready is not None:
            self._on_ready(self.grammar, why)
        with self._lock:
            waiting, self._waiting = self._waiting, []
            if why is None:
                for job in waiting:  # in order, before any job given from now on
                    self._send(*job)
                self._ready = True
            else:
                self.alive = False
        if why is None:
            self._results()
        self.alive = False
        code = self._proc.exitcode
        for jid in list(self._then):
            then = self._then.pop(jid, None)
            if then is not None:
                self._deliver(then, None, RuntimeError(self.failed) if self.failed else
                              DecoderExited(why or f"the decoder process exited (exit code {code})"))

    def _results(self) -> None:
        while True:
            try:
                jid, value, err = self._conn.recv()
            except (EOFError, OSError):
                return
            then = self._then.pop(jid, None)
            if then is not None:
                self._deliver(then, value, RuntimeError(err) if err else None)

    def close(self) -> None:
        if self._proc is None:
            return
        try:
            self._conn.send(None)
        except (OSError, ValueError):
            pass
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.kill()
