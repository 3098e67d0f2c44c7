"""The speech perceptual agent: sound in (``percept.audio``), the command it heard out (``percept.text``).

It hears what the goal agent can parse: its grammar is generated from the merged lexicon of the core and
every installed skill (:mod:`isac_arch.speech.grammar`), so a new skill's words are heard with no extra step.
Each stream is cut into utterances by voice activity detection; each utterance is decoded by pocketsphinx
(:mod:`isac_arch.speech.decoder`) and published as a :class:`~isac_arch.messages.SpokenCommand`: the same
percept as a typed command, with a confidence and the runner-up. Deciding whether to act on it is the goal
agent's: below its threshold, or where the runner-up would do something else, it asks first.

An utterance it cannot make a command of (out of the grammar, or noise) is answered on the stream's request
(``event/heard`` with ``ok: false``, and a ``response`` for ``isac say --audio``), and nothing moves.

Decoding (0.1-0.5 s of CPU an utterance) never runs in a handler: the handler cuts the utterance, hands it to
the recogniser's own process (:mod:`isac_arch.speech.worker`) and returns; the result comes back through
the agent's inbox, one more message of its own, and is published from the loop. So the loop takes audio,
queries and ticks while an utterance is decoded, and the decode runs on another core.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..agent import Agent
from ..blackboard import Incoming
from ..messages import AlternativesArgs, AudioChunk, Heard, MessageError, NoArgs, SpokenCommand
from ..skills import discover_skills, merged_lexicon
from ..speech.audio import RATE, StreamResampler
from ..speech.grammar import goals_meaning  # the decoder's process gets it from there, by name
from ..speech.worker import DecoderExited, DecoderProcess
from ..speech.vad import Utterance, UtteranceCutter

__all__ = ["SpeechAgent", "goals_meaning"]


@dataclass
class _Decoded:
    """A result of the decoder's process, on its way to the agent's loop through the inbox (the loop hands
    any item with a ``key`` and a ``payload`` to :meth:`SpeechAgent.on_message`)."""

    then: Callable[[Any, BaseException | None], None]
    value: Any
    exc: BaseException | None
    key: str = ""

    @property
    def payload(self) -> "_Decoded":
        return self


@dataclass
class _DecoderReady:
    """The decoder's process is built (``grammar``: what it hears), or could not be (``error``), on its way to
    the agent's loop through the inbox."""

    grammar: dict[str, Any] | None
    error: str | None
    key: str = ""

    @property
    def payload(self) -> "_DecoderReady":
        return self


@dataclass
class _Stream:
    cutter: UtteranceCutter
    request_id: str | None = None
    rate: int = RATE
    resampler: StreamResampler = field(default_factory=lambda: StreamResampler(RATE))
    next_seq: int = 0
    lost: int = 0
    utterances: int = 0
    last_seen: float = field(default_factory=time.monotonic)
    heard_any: bool = False
    #: the draft being decoded while the utterance's hangover runs (see _Draft)
    draft: "_Draft | None" = None


@dataclass
class _Draft:
    """An utterance decoded before its end was sure: its hypothesis is the utterance's if no speech came after
    it (the utterance ends where the draft's speech ended)."""

    end_s: float
    done: bool = False
    value: Any = None
    exc: BaseException | None = None
    #: the utterance, closed, waiting for this draft's result: what to publish it with
    then: Callable[[Any, BaseException | None], None] | None = None


class SpeechAgent(Agent):
    role = "perceptual agent: speech (pocketsphinx, the lexicon's grammar) to spoken command percepts"
    reads = ("percept.audio",)
    writes = ("percept.text", "event", "error")
    events = ("heard", "response")
    serves = ("speech.query",)
    op_args = {"alternatives": AlternativesArgs, "state": NoArgs, "ping": NoArgs}
    inbox_limit = 4096  # 100 ms chunks: a burst of sound (a file sent as fast as it goes) waits here
    default_rate_hz = 2.0  # only to forget streams that went quiet without their end
    #: utterances (and requests for more hypotheses) that may wait for the decoder; more are refused
    max_waiting = 8

    def setup(self) -> None:
        p = self.params
        self.stream_timeout_s = float(p.get("stream_timeout_s", 30.0))
        self.max_streams = int(p.get("max_streams", 8))
        #: a draft of each utterance is decoded this far into its hangover (None: only once it has ended), where
        #: its SNR (the VAD's, in the speech band) is at least draft_min_snr_db: in noise the 0.3 s of noise
        #: the draft has not heard matters (dev seeds 11+12, best hypothesis with the draft against the whole
        #: utterance: 20 dB 90.7 / 90.7 %, 10 dB 69.0 / 73.1 %, 5 dB 34.3 / 42.6 %; the VAD's SNR of the
        #: 20 dB utterances is 24-27 dB, of the 10 dB ones 14-17 dB)
        self.draft_s: float | None = 0.2
        self.draft_min_snr_db = 20.0
        self.vad = {k: float(p[k]) for k in ("threshold_db", "hangover_s", "preroll_s", "min_speech_s",
                                              "max_utterance_s") if k in p}
        self.lexicon = merged_lexicon(self.cfg.lexicon, discover_skills())
        self.meaning = goals_meaning(self.lexicon)
        # the decoder's process starts with the first sound (a group never spoken to carries none: 55-85 MB),
        # and is built while the person is still speaking
        self.decoder = DecoderProcess(self.lexicon, {str(k): str(v) for k, v in dict(p.get("pronunciations", {})).items()},
                                      lambda then, value, exc: self.bb.inbox.put(_Decoded(then, value, exc)),
                                      meaning_of=goals_meaning,
                                      on_ready=lambda g, why: self.bb.inbox.put(_DecoderReady(g, why)))
        self.streams: dict[str, _Stream] = {}
        # the second listener decides nothing below the goal agent's threshold: skipped there (the runner-up
        # is asked for after a no), so the question comes sooner
        goal = self.cfg.agents.get("goal")
        self.second_below = (None if p.get("second_listener", "when_deciding") == "always" else
                             float(goal.params.get("confirm_below", 0.975)) if goal is not None else None)
        #: the sound of the last utterances, by id, for more hypotheses if the first are refused
        self.recent: OrderedDict[str, np.ndarray] = OrderedDict()
        self._queued = 0  # jobs given to the decoder and not yet back

    def shutdown(self) -> None:
        self.decoder.close()

    def _decoder_ready(self, r: "_DecoderReady") -> None:
        if r.error is not None:
            self.log.error("%s: nothing can be heard", r.error)
            return
        g = r.grammar or {}
        if g.get("unheard"):
            self.log.warning("these words of the lexicon cannot be heard (no pronunciation: add them to "
                             "[agents.speech.params.pronunciations]): %s",
                             ", ".join(f"{w} ({s})" for w, s in sorted(g["unheard"].items())))
        self.log.info("listening for the commands of %s (%d words; decoder pid %s)",
                      ", ".join(g.get("skills", [])) or "no skill", len(g.get("words", [])), self.decoder.pid)

    def _submit(self, op: str, args: tuple[Any, ...], then: Callable[[Any, BaseException | None], None]) -> bool:
        """``op(*args)`` of the recogniser, in its process; ``then(result, exception)`` on the loop when it is
        done. False (and nothing asked) when too much already waits."""
        if self._queued >= self.max_waiting:
            return False
        self._queued += 1
        self.decoder.submit(op, args, then)
        return True

    # -- sound in -------------------------------------------------------------------------------------
    def on_message(self, msg: Incoming) -> None:
        p = msg.payload
        if isinstance(p, _DecoderReady):
            self._decoder_ready(p)
            return
        if isinstance(p, _Decoded):
            self._queued -= 1
            p.then(p.value, p.exc)
            if isinstance(p.exc, DecoderExited):  # nothing can be heard any more: the supervisor restarts us
                self.log.error("%s: the speech agent exits to be restarted", p.exc)
                raise SystemExit(1)
            return
        if not isinstance(p, AudioChunk):
            return
        self.decoder.start()  # at the first sound; nothing when it runs
        try:
            x = p.samples.to_numpy()
        except MessageError as exc:
            self.bb.error("bad_audio", f"stream {p.stream}: {exc}", key=msg.key, request_id=p.request_id)
            return
        if x.ndim != 1 or x.dtype != np.int16:
            self.bb.error("bad_audio", f"stream {p.stream}: samples must be one channel of 16-bit integer PCM "
                          f"(int16), got shape {x.shape} of {x.dtype}", key=msg.key, request_id=p.request_id)
            return
        st = self.streams.get(p.stream)
        if st is None:
            if len(self.streams) >= self.max_streams:
                oldest = min(self.streams, key=lambda k: self.streams[k].last_seen)
                self._close(oldest, "too many streams at once")
            st = self.streams[p.stream] = _Stream(UtteranceCutter(**self.vad, draft_s=self.draft_s),
                                                  request_id=p.request_id,
                                                  rate=p.rate, resampler=StreamResampler(p.rate))
        if p.rate != st.rate:
            self.bb.error("bad_audio", f"stream {p.stream}: chunk {p.seq} at {p.rate} Hz in a stream at {st.rate} Hz: "
                          "dropped (a stream keeps its rate)", key=msg.key, request_id=p.request_id)
            return
        pcm = st.resampler.push(x)
        st.last_seen = time.monotonic()
        if p.seq != st.next_seq:
            if p.seq < st.next_seq:
                self.bb.error("audio_out_of_order", f"stream {p.stream}: chunk {p.seq} after {st.next_seq - 1}: "
                              "dropped", key=msg.key, request_id=p.request_id)
                return
            st.lost += p.seq - st.next_seq
        st.next_seq = p.seq + 1
        if st.request_id is None:
            st.request_id = p.request_id
        self._take(p.stream, st, st.cutter.push(pcm))
        if p.end:
            self._take(p.stream, st, st.cutter.push(st.resampler.flush()) + st.cutter.end())
            self._close(p.stream, None)

    def tick(self, now: float) -> None:
        for sid, st in list(self.streams.items()):
            if now - st.last_seen > self.stream_timeout_s:
                self._take(sid, st, st.cutter.end())
                self._close(sid, f"no sound for {self.stream_timeout_s:g} s")

    def _close(self, sid: str, why: str | None) -> None:
        st = self.streams.pop(sid, None)
        if st is None:
            return
        if why:
            self.log.info("stream %s closed: %s", sid, why)
        if st.lost:
            self.bb.error("audio_lost", f"stream {sid}: {st.lost} chunk(s) never came", request_id=st.request_id)
        if not st.heard_any and st.request_id is not None:
            # a task always gets an answer: the sound held no utterance at all
            text = "I heard no speech in that sound" + (f" ({why})" if why else "")
            self._not_heard(st.request_id, text)

    def _take(self, sid: str, st: _Stream, ended: list[Utterance]) -> None:
        for u in ended:
            if u.draft:
                self._draft(st, u)
            else:
                self._heard(sid, st, u)

    def _draft(self, st: _Stream, u: Utterance) -> None:
        # decoded while the hangover runs: the answer comes up to 0.3 s sooner when no speech follows
        if u.snr_db < self.draft_min_snr_db:
            return
        d = _Draft(end_s=u.end_s)

        def back(value: Any, exc: BaseException | None) -> None:
            d.done, d.value, d.exc = True, value, exc
            if d.then is not None:
                d.then(value, exc)

        if self._submit("recognise", (u.pcm, u.snr_db, self.second_below), back):
            st.draft = d

    # -- what was heard -------------------------------------------------------------------------------
    def _heard(self, sid: str, st: _Stream, u: Utterance) -> None:
        t_end = time.time()
        n = st.utterances
        st.utterances += 1
        st.heard_any = True
        rid = st.request_id if n == 0 or st.request_id is None else f"{st.request_id}.{n}"
        d, st.draft = st.draft, None
        if d is not None and d.end_s == u.end_s:  # no speech after the draft: its hypothesis is the utterance's
            if d.done:
                self._recognised(sid, n, rid, u, t_end, d.value, d.exc)
            else:
                d.then = lambda r, exc: self._recognised(sid, n, rid, u, t_end, r, exc)
            return
        if not self._submit("recognise", (u.pcm, u.snr_db, self.second_below),
                            lambda r, exc: self._recognised(sid, n, rid, u, t_end, r, exc)):
            why = (f"{self._queued} utterances already wait to be heard: this one ({u.end_s - u.start_s:.1f} s "
                   f"of stream {sid}) is dropped; say it again")
            self._not_heard(rid, why, code="speech_busy", stream=sid)

    def _not_heard(self, rid: str | None, why: str, *, code: str | None = None, **heard: Any) -> None:
        """Nothing was made of the sound: said (an error ``code`` too, where the agent failed), and the request
        answered."""
        if code is not None:
            self.bb.error(code, why, request_id=rid)
        self.publish_event("heard", {"ok": False, "reason": why, **heard}, request_id=rid)
        self.publish_event("response", {"ok": False, "text": why}, request_id=rid)

    def _recognised(self, sid: str, n: int, rid: str | None, u: Utterance, t_end: float, r: Any,
                    exc: BaseException | None) -> None:
        if exc is not None:  # the decoder failed on this sound: answered, and the agent goes on
            why = f"the recogniser failed on this sound ({type(exc).__name__}: {exc})"
            self._not_heard(rid, why, code="decode_failed", stream=sid)
            return
        info = {"duration_s": round(u.end_s - u.start_s, 3), "snr_db": round(u.snr_db, 1),
                "decode_s": round(time.time() - t_end, 3), "stream": sid, "stream_s": round(u.closed_s, 3),
                "second_listener": r.second}
        if not r.text or self.meaning(r.text) is None:
            why = (f"I heard '{r.words}', which is no command I know" if r.words
                   else "I heard speech but no command I know")
            self.publish_event("heard", {"ok": False, "text": r.words, "reason": why, **info}, request_id=rid)
            self.publish_event("response", {"ok": False, "text": why + ": say it again"}, request_id=rid)
            return
        self.recent[f"{sid}:{n}"] = u.pcm
        while len(self.recent) > 16:
            self.recent.popitem(last=False)
        self.log.info("heard %r (confidence %.2f%s) in %.2f s of sound", r.text, r.confidence,
                      f", runner-up {r.alternatives[0][0]!r}" if r.alternatives else "", u.end_s - u.start_s)
        cmd = SpokenCommand(text=r.text, request_id=rid, confidence=float(np.clip(r.confidence, 0.0, 1.0)),
                            alternatives=[Heard(text=t, score=float(s)) for t, s in r.alternatives],
                            words=r.words, utterance=f"{sid}:{n}", duration_s=float(u.end_s - u.start_s),
                            t_end=t_end, stream_s=float(u.closed_s))
        # what was heard goes out before the percept: a question or goal it leads to comes after it
        self.publish_event("heard", {"ok": True, "text": r.text, "confidence": cmd.confidence,
                                     "features": r.features, **info}, request_id=rid)
        self.bb.publish(self.bb.key("percept.text"), cmd)

    def op_state(self, args: dict[str, Any], arrays: dict[str, Any]) -> dict[str, Any]:
        """What the agent is doing: utterances waiting for (or in) the decoder, open streams."""
        return {"decoding": self._queued, "streams": sorted(self.streams), "recent": list(self.recent),
                "decoder": ("failed" if self.decoder.failed else "ready" if self.decoder.grammar is not None else
                            "starting" if self.decoder.started else "not started (starts at the first sound)")}

    def op_alternatives(self, args: dict[str, Any], arrays: dict[str, Any]) -> Any:
        pcm = self.recent.get(args["utterance"])
        if pcm is None:
            return {"ok": False, "texts": [], "error": f"no recent utterance {args['utterance']!r}"}
        known = list(args.get("known", []))
        d = self.defer()  # answered when the decoder's result comes back to the loop

        def answer(texts: Any, exc: BaseException | None) -> None:
            if exc is not None:
                d.fail(f"the recogniser failed on {args['utterance']!r}: {type(exc).__name__}: {exc}")
            else:
                d.resolve({"ok": True, "texts": texts})

        if not self._submit("more", (pcm, known), answer):
            return {"ok": False, "texts": [], "error": f"{self._queued} utterances wait to be heard: try later"}
        return d
