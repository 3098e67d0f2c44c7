"""Benchmark: spoken commands, synthesised, through the speech agent of a real group to the goal percept.

Each utterance is a random command of the merged lexicon (numbers, "ten", sequences with "and", a size and a
speed, "please", "isac", gestures), spoken by espeak-ng in one of six voices at one of three rates and three
pitches, clean (the synthesiser's own output with digital silence around it, as ``espeak-ng -w`` writes it)
and with white noise added at 20, 10 and 5 dB SNR (over the speech's own power, silence around it
excluded). It goes as a user's would: ``percept.audio`` chunks to a group of the speech and goal agents
(Zenoh, processes), and the bench watches what comes back on the blackboard. When the robot asks ("Did you
say: write six?") the bench answers as a truthful user, by text (``percept.text``: yes when the question is
the command it said, else no), and counts the question.

Figures: *heard right* (the recogniser's best hypothesis means the command said), *done right* (the goal
published, directly or after a yes, is the command said), *wrong actions* (a goal published without a
question that is not the command said: what would have been executed on a word not heard), how often it
asked, and the latency from the end of an utterance (the end of the chunk in which the speech agent's VAD
closed it, sent at the pace of speech) to the goal (or the question) on the blackboard.

Seeds: ``--fit`` fits the confidence model on the utterances of its seed (default 1) and writes
``isac_arch/speech/confidence.json``; the figures are reported on another seed (default 2).

Real voices: the recordings of people that Debian's pocketsphinx-testdata ships (numbers said one by one, "go forward
ten meters", playing cards) are decoded by the same recogniser with their own grammars.
"""

from __future__ import annotations

import io
import math
import queue
import random
import shutil
import subprocess
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any, Callable

import numpy as np

__all__ = ["bench_speech", "rows", "make_commands", "synthesise", "add_noise", "VOICES", "REAL_RECORDINGS",
           "real_recordings", "BENCHMARK"]

VOICES = ("en-us", "en-us+f2", "en-us+m3", "en-gb", "en-us+f4", "en-us+klatt")
RATES = (130, 170, 210)  # words a minute
PITCHES = (30, 50, 70)
#: the levels: None is clean (no noise added), the others dB SNR
SNRS: tuple[float | None, ...] = (None, 20.0, 10.0, 5.0)
TESTDATA = Path("/usr/share/pocketsphinx/test/data")

_NUMBERS_JSGF = ("#JSGF V1.0;\ngrammar numbers;\npublic <numbers> = <d>+;\n"
                 "<d> = zero | oh | one | two | three | four | five | six | seven | eight | nine;\n")
#: file (under pocketsphinx-testdata's data folder), what the speaker said, the grammar (JSGF or a .gram)
REAL_RECORDINGS = (
    ("goforward.raw", "go forward ten meters", "goforward.gram"),
    ("tidigits/dhd.2934z.raw", "two nine three four zero", _NUMBERS_JSGF),
    ("cards/001.wav", "ten of clubs", "cards/cards.gram"),
    ("cards/002.wav", "four queen of clubs", "cards/cards.gram"),
    ("cards/003.wav", "seven of clubs", "cards/cards.gram"),
    ("cards/004.wav", "five five", "cards/cards.gram"),
    ("cards/005.wav", "eight of spades four of clubs seven of hearts", "cards/cards.gram"),
)


# -- the utterances ---------------------------------------------------------------------------------------
def _words_of(lexicon: dict[str, list[dict[str, Any]]], skill: str, cat: str) -> list[str]:
    # an object that is an action word too ("wave") begins a new clause to the parser: not said as an object
    return sorted(w for w, ms in lexicon.items() if w.isalpha()
                  and any(m["category"] == cat and m["skill"] == skill for m in ms)
                  and (cat == "action" or not any(m["category"] == "action" for m in ms)))


def level_name(snr_db: float | None) -> str:
    """A level's key in the results: "clean", or its SNR ("20")."""
    return "clean" if snr_db is None else f"{snr_db:g}"


def parse_levels(text: str) -> tuple[float | None, ...]:
    """``clean,20,10,5`` as levels (ValueError on anything else, a NaN or an infinity too)."""
    out = tuple(None if t.strip().lower() == "clean" else float(t) for t in text.split(","))
    if any(s is not None and not math.isfinite(s) for s in out):
        raise ValueError(f"a level is 'clean' or a finite SNR in dB, not {text!r}")
    return out


def make_commands(lexicon: dict[str, list[dict[str, Any]]], n: int, rng: random.Random,
                  skills: tuple[str, ...] = ("writing", "gesture")) -> list[str]:
    """``n`` random spoken commands of ``lexicon`` (words only, as a person says them)."""
    have = [s for s in skills if _words_of(lexicon, s, "action") and _words_of(lexicon, s, "object")]
    if not have:
        raise ValueError(f"none of the skills {skills} is installed: nothing to say")
    sizes = ["twenty millimetres tall", "thirty millimetres tall", "forty millimetres", "twenty five millimetres",
             "three centimetres tall", "fifty millimetres high"]
    speeds = ["slowly", "quickly", "twice as fast"]
    out = []
    for _ in range(n):
        skill = have[0] if len(have) == 1 or rng.random() < 0.8 else rng.choice(have[1:])
        verb = rng.choice(_words_of(lexicon, skill, "action"))
        k = rng.choices([1, 2, 3], weights=[6, 3, 1])[0]
        objs = " and ".join(rng.choice(_words_of(lexicon, skill, "object")) for _ in range(k))
        words = [verb, objs]
        r = rng.random()
        if r < 0.2:
            words.append(rng.choice(sizes))
        elif r < 0.35:
            words.append(rng.choice(speeds))
        if rng.random() < 0.3:
            words.insert(0, "please")
        if rng.random() < 0.1:
            words.insert(0, "isac")
        out.append(" ".join(words))
    return out


def synthesise(text: str, voice: str, rate: int, pitch: int) -> np.ndarray:
    """``text`` spoken by espeak-ng, as 16 kHz int16."""
    from ..speech.audio import read_wav

    exe = shutil.which("espeak-ng")
    if exe is None:
        raise RuntimeError("espeak-ng is not installed (make setup installs it: scripts/system-deps.sh)")
    r = subprocess.run([exe, "-v", voice, "-s", str(rate), "-p", str(pitch), "--stdout", text],
                       capture_output=True, timeout=60)
    if r.returncode != 0 or not r.stdout:
        raise RuntimeError(f"espeak-ng -v {voice} failed: {r.stderr.decode(errors='replace').strip()}")
    return read_wav(io.BytesIO(r.stdout))


def add_noise(x: np.ndarray, snr_db: float | None, rng: np.random.Generator, *, before_s: float = 0.5,
              after_s: float = 0.8) -> np.ndarray:
    """``x`` with silence around it, and white noise at ``snr_db`` over the speech's power (the frames within
    40 dB of the loudest: pauses excluded); None: no noise."""
    x = np.asarray(x, dtype=np.float64)
    frames = x[: len(x) // 160 * 160].reshape(-1, 160)
    e = (frames ** 2).mean(axis=1)
    p = float(e[e > e.max() * 1e-4].mean()) if len(e) else 1.0
    y = np.r_[np.zeros(int(before_s * 16000)), x, np.zeros(int(after_s * 16000))]
    if snr_db is not None:
        y = y + rng.normal(0.0, np.sqrt(p / 10 ** (snr_db / 10.0)), len(y))
    return np.clip(np.round(y), -32768, 32767).astype(np.int16)


def real_recordings(root: Path = TESTDATA) -> list[tuple[str, str, np.ndarray, str]]:
    """The real recordings present (name, transcript, 16 kHz int16, JSGF); [] without pocketsphinx-testdata."""
    from ..speech.audio import read_wav

    out = []
    for f, said, gram in REAL_RECORDINGS:
        p = root / f
        if not p.exists():
            continue
        pcm = np.fromfile(p, "<i2") if p.suffix == ".raw" else read_wav(p)  # .raw: 16 kHz 16-bit mono
        jsgf = gram if gram.startswith("#JSGF") else (root / gram).read_text()
        out.append((f, said, pcm, jsgf))
    return out


def _real(progress: Callable[[str], None]) -> dict[str, Any]:
    from ..speech.decoder import Recogniser
    from ..speech.vad import UtteranceCutter

    recs = real_recordings()
    rows = []
    for f, said, pcm, jsgf in recs:
        rec = Recogniser({}, jsgf=jsgf, meaning=lambda t: t)
        cut = UtteranceCutter()
        us = cut.push(pcm) + cut.end()
        heard = " ".join(rec.recognise(u.pcm, u.snr_db).words for u in us)
        rows.append({"file": f, "said": said, "heard": heard, "right": heard == said, "utterances": len(us)})
    progress(f"real recordings: {sum(r['right'] for r in rows)}/{len(rows)} read right")
    return {"n": len(rows), "right": sum(r["right"] for r in rows), "rows": rows}


# -- through the group ------------------------------------------------------------------------------------
def _meaning_of(lexicon: dict[str, list[dict[str, Any]]]) -> Callable[[str], Any]:
    from ..agents.speech import goals_meaning
    from ..speech.grammar import to_command_text

    m = goals_meaning(lexicon)
    return lambda words: m(to_command_text(words))


def _goal_key(goals: list[dict[str, Any]]) -> Any:
    return tuple((g["skill"], g["action"], g["object"], tuple(sorted(g["modifiers"].items()))) for g in goals)


def _say(g: Any, events: "queue.Queue", pcm: np.ndarray, truth: Any, *, pace: float | None,
         timeout: float) -> dict[str, Any]:
    """One utterance through the group, answered as a truthful user would; what happened."""
    from ..messages import TextCommand
    from ..speech.send import chunks_of, send_audio

    rid = uuid.uuid4().hex[:12]
    sent: list[tuple[int, int, int, float]] = []
    send_audio(g.bb, chunks_of(pcm), stream=rid, request_id=rid, pace=pace,
               on_chunk=lambda *a: sent.append(a))
    out: dict[str, Any] = {"asked": 0, "questions": [], "executed": None, "confirmed": False, "heard": None}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            m = events.get(timeout=max(0.01, deadline - time.monotonic()))
        except queue.Empty:
            break
        p = m.payload
        if getattr(p, "request_id", None) != rid:
            continue
        name, d = getattr(p, "name", m.env.kind), getattr(p, "data", {})
        if name == "heard":
            out["heard"] = d
            if "stream_s" in d and "t_reacted" not in out:
                # the chunk that held the point where the VAD closed the utterance, and when it was sent
                s = int(round(float(d["stream_s"]) * 16000))
                t_sent = next((t for _, off, n, t in sent if off <= s < off + n), sent[-1][3])
                out["t_closed_sent"] = t_sent
        elif name == "confirm":
            out.setdefault("t_reacted", m.env.t)
            out["asked"] += 1
            yes = _goal_key(d["goals"]) == truth
            out["questions"].append({"question": d["question"], "yes": yes})
            g.inject("percept/text", TextCommand(text="yes" if yes else "no", request_id=uuid.uuid4().hex[:12]))
            out["confirmed"] = out["confirmed"] or yes
        elif name == "goal":
            out.setdefault("t_reacted", m.env.t)
            out["t_goal"] = m.env.t
            out["executed"] = _goal_key(d["goals"])
            out["goal_command"] = d["command"]
            break
        elif name == "response" and not d.get("ok", True):
            out["refused"] = d.get("text", "")
            break
    else:
        out["timeout"] = True
    while out["heard"] is None and time.monotonic() < deadline:  # events of two agents may cross on the way
        try:
            m = events.get(timeout=2.0)
        except queue.Empty:
            break
        if getattr(m.payload, "request_id", None) == rid and getattr(m.payload, "name", "") == "heard":
            out["heard"] = m.payload.data
    return out


def bench_speech(*, seed: int = 2, n_commands: int = 108, snrs: tuple[float | None, ...] = SNRS,
                 voices: tuple[str, ...] = VOICES, latency_n: int = 24, fit: bool = False,
                 confirm_below: float | None = None, progress: bool = True) -> dict[str, Any]:
    """Synthesise, speak to a real group, score. ``fit``: fit the confidence model on this seed instead of
    judging it (the figures of a fitted seed are not a measure)."""
    from ..config import load_config
    from ..skills import discover_skills, merged_lexicon
    from ..testing import running_group

    say: Callable[[str], None] = (lambda s: print(f"[bench speech] {s}", flush=True)) if progress else (lambda s: None)
    t_start = time.monotonic()
    cfg = load_config(None)
    lexicon = merged_lexicon(cfg.lexicon, discover_skills())
    meaning = _meaning_of(lexicon)
    rng = random.Random(seed)
    nrng = np.random.default_rng(seed)
    commands = make_commands(lexicon, n_commands, rng)
    plan = []
    for i, words in enumerate(commands):
        voice, rate, pitch = voices[i % len(voices)], RATES[(i // len(voices)) % 3], PITCHES[(i // (3 * len(voices))) % 3]
        plan.append({"words": words, "voice": voice, "rate": rate, "pitch": pitch})
    say(f"seed {seed}: synthesising {len(plan)} commands x {len(snrs)} levels ({', '.join(map(level_name, snrs))}; "
        f"{len(voices)} voices, rates {RATES}, pitches {PITCHES})")
    clean = {i: synthesise(p["words"], p["voice"], p["rate"], p["pitch"]) for i, p in enumerate(plan)}
    utts = []
    for snr in snrs:
        for i, p in enumerate(plan):
            utts.append({**p, "snr_db": snr, "pcm": add_noise(clean[i], snr, nrng), "truth": meaning(p["words"])})
    bad = [u["words"] for u in utts if u["truth"] is None]
    if bad:
        raise RuntimeError(f"the bench made commands the parser refuses: {bad[:3]}")
    thr = float(confirm_below if confirm_below is not None else cfg.agents["goal"].params.get("confirm_below", 0.9))
    overrides = {"agents.goal.params.confirm_below": thr, "agents.goal.params.confirm_timeout_s": 30.0,
                 # a fit measures every feature: the second listener always listens
                 "agents.speech.params.second_listener": "always" if fit else "when_deciding"}
    results = []
    with tempfile.TemporaryDirectory(prefix="isac-bench-speech-") as d:
        with running_group(Path(d), agents=["goal", "speech"], overrides=overrides, timeout=120) as g:
            events = g.listen("event/*")
            say(f"group up; {len(utts)} utterances through it, as fast as they go")
            for k, u in enumerate(utts):
                r = _say(g, events, u["pcm"], u["truth"], pace=None, timeout=30.0)
                results.append(_score(u, r, meaning))
                if progress and (k + 1) % 50 == 0:
                    say(f"{k + 1}/{len(utts)}: heard right {np.mean([x['heard_right'] for x in results]):.1%}, "
                        f"wrong actions {sum(x['wrong_action'] for x in results)}")
            lat = []
            noisy = [s for s in snrs if s is not None]
            at = max(noisy) if noisy else None  # the quietest noise: as before the clean level came
            pick = [u for u in utts if u["snr_db"] == at][:latency_n]
            say(f"latency: {len(pick)} utterances at {level_name(at)} dB, sent at the pace of speech")
            for u in pick:
                r = _say(g, events, u["pcm"], u["truth"], pace=1.0, timeout=30.0)
                if "t_reacted" in r and "t_closed_sent" in r:
                    lat.append({"reaction_ms": 1e3 * (r["t_reacted"] - r["t_closed_sent"]),
                                "goal_direct": r["asked"] == 0 and r["executed"] is not None,
                                "decode_ms": 1e3 * float((r["heard"] or {}).get("decode_s", float("nan")))})
    out = _summary(results, snrs, voices)
    out.update({"seed": seed, "n_commands": n_commands, "n_utterances": len(results), "voices": list(voices),
                "rates": list(RATES), "pitches": list(PITCHES), "snrs_db": list(snrs),
                "levels": [level_name(s) for s in snrs], "confirm_below": thr,
                "fitted_on_this_seed": fit, "noise": "white Gaussian, over the speech's power",
                "elapsed_s": round(time.monotonic() - t_start, 1)})
    direct = [x["reaction_ms"] for x in lat if x["goal_direct"]]
    out["latency"] = {"n": len(lat), "reaction_p50_ms": _p(lat, "reaction_ms", 50),
                      "reaction_p90_ms": _p(lat, "reaction_ms", 90),
                      "goal_direct_n": len(direct),
                      "goal_direct_p50_ms": float(np.median(direct)) if direct else float("nan"),
                      "decode_p50_ms": _p(lat, "decode_ms", 50)}
    out["real"] = _real(say)
    out["utterances"] = results
    if fit:
        from ..speech.decoder import fit_confidence

        rows_fit = [(x["features"], x["heard"] or "", x["heard_right"]) for x in results if x["features"]]
        model = fit_confidence(rows_fit, meta={"seed": seed, "voices": list(voices), "snrs_db": list(snrs)})
        conf = model.pop("fitted_confidence")
        out["fit"] = {"n": model["n"], "n_right": model["n_right"], "coef": model["coef"]}
        # the lowest threshold that would have let no wrong hypothesis through on this seed, and what asking
        # below it would cost: how often a right one is asked about
        wrong = [c for c, (_, _, ok) in zip(conf, rows_fit) if not ok]
        right = [c for c, (_, _, ok) in zip(conf, rows_fit) if ok]
        top = max(wrong) if wrong else 0.0
        out["fit"]["max_conf_wrong"] = top
        out["fit"]["right_asked_at_that"] = float(np.mean([c <= top for c in right])) if right else 0.0
        for s_ in snrs:
            w = [c for c, x in zip(conf, [x for x in results if x["features"]]) if x["snr_db"] == s_ and not x["heard_right"]]
            rr = [c for c, x in zip(conf, [x for x in results if x["features"]]) if x["snr_db"] == s_ and x["heard_right"]]
            out["fit"][level_name(s_)] = {"max_conf_wrong": max(w) if w else 0.0,
                                      "right_above": float(np.mean([c > (max(w) if w else 0.0) for c in rr])) if rr else 0.0}
    say(f"done in {out['elapsed_s']:.0f} s")
    return out


def _p(xs: list[dict[str, Any]], k: str, q: float) -> float:
    v = [x[k] for x in xs if np.isfinite(x[k])]
    return float(np.percentile(v, q)) if v else float("nan")


def _score(u: dict[str, Any], r: dict[str, Any], meaning: Callable[[str], Any]) -> dict[str, Any]:
    h = r["heard"] or {}
    heard = meaning(h.get("text", "")) if h.get("ok") else None
    executed = r["executed"]
    return {"words": u["words"], "voice": u["voice"], "rate": u["rate"], "pitch": u["pitch"], "snr_db": u["snr_db"],
            "heard": h.get("text"), "confidence": h.get("confidence"), "features": h.get("features"),
            "heard_right": heard == u["truth"], "asked": r["asked"],
            "done_right": executed == u["truth"],
            # executed without a question, and not what was said: the action on a word not heard
            "wrong_action": executed is not None and r["asked"] == 0 and executed != u["truth"],
            "refused": executed is None, "timeout": bool(r.get("timeout"))}


def _summary(res: list[dict[str, Any]], snrs: tuple[float | None, ...], voices: tuple[str, ...]) -> dict[str, Any]:
    def agg(xs: list[dict[str, Any]]) -> dict[str, Any]:
        n = len(xs)
        return {"n": n, "heard_right": float(np.mean([x["heard_right"] for x in xs])) if n else float("nan"),
                "done_right": float(np.mean([x["done_right"] for x in xs])) if n else float("nan"),
                "wrong_actions": int(sum(x["wrong_action"] for x in xs)),
                "asked": float(np.mean([x["asked"] > 0 for x in xs])) if n else float("nan"),
                "asked_when_right": float(np.mean([x["asked"] > 0 for x in xs if x["heard_right"]]))
                if any(x["heard_right"] for x in xs) else float("nan"),
                "timeouts": int(sum(x["timeout"] for x in xs))}

    return {"all": agg(res),
            "by_snr": {level_name(s): agg([x for x in res if x["snr_db"] == s]) for s in snrs},
            "by_voice": {v: agg([x for x in res if x["voice"] == v]) for v in voices},
            "by_voice_snr": {f"{v}@{level_name(s)}": agg([x for x in res if x["voice"] == v and x["snr_db"] == s])
                             for v in voices for s in snrs},
            "by_rate": {str(r): agg([x for x in res if x["rate"] == r]) for r in RATES},
            "errors": [{k: x[k] for k in ("words", "heard", "voice", "rate", "snr_db", "confidence", "asked",
                                          "done_right")} for x in res if not x["heard_right"]][:60]}


def rows(r: dict[str, Any]) -> list[Any]:
    from .registry import Row, at_least, at_most

    by = r["by_snr"]
    s20 = by.get("20", {})
    levels = r.get("levels") or [f"{s:g}" for s in r["snrs_db"]]  # a result of before the clean level
    out = [
        Row("utterances (commands x levels)", f"{r['n_utterances']} ({r['n_commands']} x {len(levels)}: "
            f"{', '.join(levels)})", "≥ 300", r["n_utterances"] >= 300),
        Row("seed (confidence fitted on another)", str(r["seed"]), "" if not r["fitted_on_this_seed"] else
            "fitted on this seed: no measure", None if not r["fitted_on_this_seed"] else False),
    ]
    if "clean" in by:
        c = by["clean"]
        out += [Row("clean: heard right", f"{c['heard_right']:.1%}", "≥ 95 %", at_least(c["heard_right"], 0.95)),
                Row("clean: done right (after any question)", f"{c['done_right']:.1%}", "≥ 98 %",
                    at_least(c["done_right"], 0.98)),
                Row("clean: asked when it had heard right", f"{c['asked_when_right']:.1%}", "≤ 25 %",
                    at_most(c["asked_when_right"], 0.25))]
    if s20:
        out += [Row("exact command at 20 dB (done right, after any question)", f"{s20['done_right']:.1%}",
                    "≥ 95 %", at_least(s20["done_right"], 0.95)),
                Row("20 dB: asked when it had heard right", f"{s20['asked_when_right']:.1%}", "≤ 25 %",
                    at_most(s20["asked_when_right"], 0.25))]
    for s, a in by.items():
        name = s if s == "clean" else f"{s} dB"
        out += [Row(f"{name}: heard right / done right / asked", f"{a['heard_right']:.1%} / {a['done_right']:.1%} / "
                    f"{a['asked']:.1%}"),
                Row(f"{name}: wrong actions (executed without asking)", str(a["wrong_actions"]), "0",
                    a["wrong_actions"] == 0)]
    out.append(Row("asked when it had heard right, all levels (the cost of confirming)",
                   f"{r['all']['asked_when_right']:.1%}"))
    for v, a in r["by_voice"].items():
        per = " ".join(f"{r['by_voice_snr'][f'{v}@{s}']['heard_right']:.0%}" for s in levels)
        out.append(Row(f"voice {v}: heard right at {'/'.join(levels)}; done right", f"{per}; {a['done_right']:.0%}"))
    lat = r["latency"]
    out += [Row("end of utterance -> goal or question, p50", f"{lat['reaction_p50_ms']:.0f} ms", "≤ 300 ms",
                at_most(lat["reaction_p50_ms"], 300.0)),
            Row("end of utterance -> goal (not asked), p50", f"{lat['goal_direct_p50_ms']:.0f} ms "
                f"(n={lat['goal_direct_n']})"),
            Row("decode of an utterance, p50", f"{lat['decode_p50_ms']:.0f} ms")]
    real = r.get("real", {})
    if real.get("n"):
        out.append(Row("real recordings (pocketsphinx-testdata) read right", f"{real['right']}/{real['n']}",
                       "all", real["right"] == real["n"]))
    return out


def _run(**kw: Any) -> dict[str, Any]:
    return bench_speech(**kw)


def _spec() -> Any:
    from .registry import Benchmark

    return Benchmark("speech", "Spoken commands: espeak-ng voices x rates x pitches x noise, through the speech "
                     "agent to the goal percept", _run, rows, {"progress": False}, issue="#16")


BENCHMARK = _spec()
