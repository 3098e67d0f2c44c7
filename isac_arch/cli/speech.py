"""``isac say --audio FILE.wav`` and ``isac listen``: spoken commands, through the speech perceptual agent.

The sound goes to ``percept.audio`` in chunks; the speech agent cuts utterances from it, decodes them and
publishes what it heard; the goal agent may ask before acting ("Did you say: write the number 6?"), and a yes or
a no comes back by voice or by text (``isac say yes``; at a terminal, typed at the prompt).
"""

from __future__ import annotations

import select
import sys
import time
import uuid
from pathlib import Path
from typing import Annotated, Any, Iterator, Optional

import numpy as np
import typer

from ..blackboard import Blackboard, Incoming
from ..messages import TextCommand
from ..speech.audio import RATE, AudioError, microphone, read_wav, wav_chunks
from ..speech.send import chunks_of, send_audio  # here before, and still named from here
from .common import ConfigOpt, JsonOpt, connected, console, fail, get_config, print_json, print_jsonl

__all__ = ["send_audio", "say_audio", "listen_cmd", "chunks_of"]


def _need_agents(bb: Blackboard, robot: str, what: str) -> None:
    alive = bb.alive(timeout=1.0)
    missing = [a for a in ("speech", "goal") if a not in alive]
    if missing:
        fail(f"robot {robot}'s group has no {' and no '.join(missing)} agent alive (`isac ps`): no one would "
             f"take {what}; `isac restart {missing[0]}`, or enable [agents.{missing[0]}] in the config")


def _ask_terminal(bb: Blackboard, question: str, timeout_s: float) -> None:
    """At a terminal, the answer may be typed: it goes out as a text command, as `isac say yes` would."""
    console.print(f"{question} [yes/no, {timeout_s:g} s] ", end="", highlight=False, markup=False)
    sys.stdout.flush()
    ready, _, _ = select.select([sys.stdin], [], [], timeout_s)
    if not ready:
        console.print("")
        return
    line = sys.stdin.readline().strip()
    if line:
        bb.publish(bb.key("percept.text"), TextCommand(text=line[:2000], request_id=uuid.uuid4().hex[:12]))


def say_audio(audio: Path, config: Optional[Path], timeout: float, json_: bool) -> None:
    """``isac say --audio FILE``: the file's sound to the speech agent; print what it heard and the answer."""
    try:
        pcm = read_wav(audio) if str(audio) != "-" else read_wav(sys.stdin.buffer)
    except AudioError as exc:
        fail(f"cannot take {audio}: {exc}", 2)
    if not len(pcm):
        fail(f"{audio} holds no sound", 2)
    cfg = get_config(config)
    rid = uuid.uuid4().hex[:12]
    with connected(cfg) as bb:
        _need_agents(bb, cfg.robot, str(audio))
        bb.subscribe(bb.pattern("event"))
        bb.subscribe(bb.pattern("error"))
        time.sleep(0.2)
        # the recogniser wants silence around the words: a file cut tight gets a little
        pad = np.zeros(int(0.3 * RATE), np.int16)
        send_audio(bb, chunks_of(np.r_[pad, pcm, np.zeros(int(0.6 * RATE), np.int16)]), stream=rid,
                   request_id=rid)
        deadline = time.monotonic() + timeout
        msg = None
        while True:
            left = deadline - time.monotonic()
            try:
                m = bb.wait_for(lambda m: getattr(m.payload, "request_id", None) == rid, max(0.01, left))
            except TimeoutError:
                fail(f"no response to {audio} within {timeout:g} s")
            name = getattr(m.payload, "name", "")
            if json_ and m.env.kind == "event" and name in ("heard", "confirm"):
                print_jsonl(m.env.model_dump(mode="json"))
            if name == "heard" and not json_ and m.payload.data.get("ok"):
                d = m.payload.data
                console.print(f"heard: {d.get('text')} (confidence {d.get('confidence', 0):.2f})", highlight=False)
            elif name == "confirm":
                d = m.payload.data
                if not json_ and sys.stdin.isatty():
                    _ask_terminal(bb, d["question"], float(d.get("timeout_s", 20.0)))
                elif not json_:
                    console.print(f"{d['question']} (answer within {d.get('timeout_s', 20):g} s: isac say yes, "
                                  "or isac say no)", highlight=False)
            elif name == "response" or m.env.kind == "error":
                msg = m
                if m.env.kind == "error":
                    try:  # the agent that failed answers with a response too: prefer it
                        msg = bb.wait_for(lambda x: getattr(x.payload, "request_id", None) == rid
                                          and getattr(x.payload, "name", "") == "response", 2.0)
                    except TimeoutError:
                        pass
                break
    p = msg.payload
    if json_:
        print_json(msg.env.model_dump(mode="json"))
    elif msg.env.kind == "error":
        console.print(p.message, highlight=False, markup=False)
    else:
        console.print(p.data.get("text", ""), highlight=False, markup=False)
    if msg.env.kind == "error" or not p.data.get("ok", True):
        raise typer.Exit(1)


def listen_cmd(
    wav: Annotated[Optional[str], typer.Option("--wav", help="A WAV file, stream or named pipe to listen to "
                                                "('-': standard input) instead of the microphone")] = None,
    device: Annotated[Optional[str], typer.Option(help="The ALSA capture device (arecord -D)")] = None,
    realtime: Annotated[bool, typer.Option(help="Send a WAV file at the pace it would be spoken")] = False,
    config: ConfigOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Listen for spoken commands: the microphone (arecord), or a WAV stream or named pipe. Prints what was
    heard, each question the robot asks and each answer; Ctrl-C stops."""
    src: Any = None
    if wav is not None:
        if wav == "-":
            src = sys.stdin.buffer
        else:
            path = Path(wav)
            if not path.exists():
                fail(f"--wav {wav}: no such file or pipe", 2)
            src = path
        try:
            it = wav_chunks(src)
            first = next(it, None)
        except AudioError as exc:
            fail(f"cannot listen to {wav}: {exc}", 2)
    else:
        try:
            it = microphone(device=device)
            first = next(it, None)
        except AudioError as exc:
            fail(str(exc), 1)
    cfg = get_config(config)
    stream = f"listen-{uuid.uuid4().hex[:8]}"
    with connected(cfg) as bb:
        _need_agents(bb, cfg.robot, "what it hears")
        q: Any = __import__("queue").Queue()
        bb.subscribe(bb.pattern("event"), q)
        time.sleep(0.2)

        def chunks() -> Iterator[np.ndarray]:
            if first is not None:
                yield first
            for c in it:
                yield c
                _show(q, json_)

        console.print(f"listening ({wav or 'microphone'}); Ctrl-C stops", highlight=False) if not json_ else None
        try:
            send_audio(bb, chunks(), stream=stream, request_id=stream,
                       pace=1.0 if (realtime and wav is not None) else None)
        except KeyboardInterrupt:
            pass  # the stream was closed: what it held is still decoded and answered
        # what the last utterance makes happen: its answer comes after the stream's end
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            _show(q, json_, wait=0.2)


def _show(q: Any, json_: bool, wait: float = 0.0) -> None:
    import queue as _q

    while True:
        try:
            m: Incoming = q.get(timeout=wait) if wait else q.get_nowait()
        except _q.Empty:
            return
        wait = 0.0
        name = getattr(m.payload, "name", "")
        d = getattr(m.payload, "data", {})
        if name not in ("heard", "confirm", "response", "goal"):
            continue
        if json_:
            print_jsonl(m.env.model_dump(mode="json"))
        elif name == "heard":
            console.print(f"heard: {d.get('text') or '?'}" + (f" (confidence {d['confidence']:.2f})"
                          if d.get("confidence") is not None else f" ({d.get('reason', '')})"), highlight=False,
                          markup=False)
        elif name == "confirm":
            console.print(f"robot: {d['question']} (say yes or no, or isac say yes)", highlight=False, markup=False)
        elif name == "goal":
            console.print(f"goal: {d.get('command')}", highlight=False, markup=False)
        else:
            console.print(f"robot: {d.get('text', '')}", highlight=False, markup=False)


def bench_speech_cmd(
    json_: JsonOpt = False,
    seed: Annotated[int, typer.Option(help="The seed of the commands, voices' order and noise (the shipped "
                                           "confidence model was fitted on seed 1: report another)")] = 2,
    commands: Annotated[int, typer.Option(help="Commands, each said at every noise level")] = 108,
    latency: Annotated[int, typer.Option(help="Utterances sent at the pace of speech for the latency")] = 24,
    snr: Annotated[Optional[str], typer.Option(help="Levels, comma-separated: 'clean' (no noise) or dB SNR "
                                                    "(default clean,20,10,5)")] = None,
    confirm_below: Annotated[Optional[float], typer.Option(help="The goal agent's threshold (default: the "
                                                           "config's)")] = None,
    fit: Annotated[bool, typer.Option("--fit", help="Fit the confidence model on this seed and write it to "
                                      "isac_arch/speech/confidence.json (its figures are then no measure)")] = False,
    check: Annotated[bool, typer.Option("--check", help="Exit 1, naming them, if any goal is missed")] = False,
) -> None:
    """Spoken commands synthesised by espeak-ng (6 voices x 3 rates x 3 pitches, clean and with noise at 20/10/5
    dB) through
    the speech agent of a real group: heard right, done right, wrong actions, how often it asked, latency."""
    from ..bench.speech import SNRS, bench_speech, parse_levels, rows
    from .bench import report

    try:
        snrs = parse_levels(snr) if snr else SNRS
    except ValueError:
        fail(f"--snr wants 'clean' or numbers, separated by commas, e.g. clean,20,10,5; got {snr!r}", 2)
    if commands < 1 or latency < 0:
        fail("--commands must be >= 1 and --latency >= 0", 2)
    if confirm_below is not None and not 0.0 <= confirm_below <= 1.0:
        fail(f"--confirm-below must be within 0 and 1; got {confirm_below}", 2)
    r = bench_speech(seed=seed, n_commands=commands, snrs=snrs, latency_n=latency, fit=fit,
                     confirm_below=confirm_below, progress=not json_)
    report(f"speech: {r['n_utterances']} utterances, seed {r['seed']}, confirm below {r['confirm_below']:g}",
           r, rows(r), json_, check)
