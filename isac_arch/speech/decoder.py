"""The recogniser: pocketsphinx 5 (its US-English acoustic model and dictionary, shipped in the wheel) with the
grammar of the merged lexicon, and a confidence for what it heard.

Each utterance is decoded twice once its end is known (the cepstral mean is the utterance's own), by two
listeners of different ears: the acoustic model's own frequency scale, and the frequency axis compressed by
1.1 (as for a shorter vocal tract: the best single listener on the development seeds, and the best second
one). The first's best hypothesis is what was heard; the second's, where it means something else, is the
runner-up. Where the first reaches no end of the grammar (or nothing that parses), the second's is what was
heard. A third listener (the frequency axis stretched by 0.9) and a fourth (compressed by 1.25) are asked whether
they mean the same: their agreements are features of the confidence (on dev seed 11 the third disagreed with 3 of
the 5 clean wrong hypotheses, the most confident of them among them, and with 2 of the 43 right ones; on dev
seeds 11 and 12 the fourth disagreed with 12 of 22 clean wrong ones, the most confident three among them, and
with 15 of 194 right ones). When the confidence would stay below the goal agent's threshold even if the second
(then the third and fourth) agreed, they are not asked (the robot will ask whatever it says).

After a no, :meth:`Recogniser.more` looks for what else it may have been, up to three meanings not asked
about yet: the second listener, a third (warp 0.9), then the best two of the heard words with one object word
changed for another of its skill (the first listener decodes the utterance against a grammar of just those:
"print three" for a said "print six" is the commonest miss, and its near neighbours hold the truth more often
than other listeners do), then two more listeners (1.2, 0.8). The order was chosen on development seeds (11,
12) of the benchmark, disjoint from its fitting and measured seeds (docs/speech.md). (The lattice's n-best
list would be the textbook runner-up: it cost more than the decode itself and, over a grammar, rarely held
another meaning. A listener decoding as the sound comes, with a running cepstral mean, cost nothing at the
end but read a third fewer commands right.)

Every utterance is heard no cleaner than :data:`FLOOR_DB` (25 dB SNR over its speech): white noise, the same
for the same sound, is added to a cleaner one (:func:`~isac_arch.speech.audio.noise_floor`). A recording
always has such a floor; a synthesiser's output (``espeak-ng -w``) has none, and clean it was misheard badly:
37 of 108 development utterances right (issue 27: "write four" heard as "cancel", confidence 0.99). Measured on
them, the cause is the words' own spectrum, not the silence around them: noise added only inside the words
(30 dB) made 32 of 36 right, noise only in the digital silence 16 of 36, and padding 0.1 to 1 s of zeros,
pocketsphinx's ``dither`` (half a bit, 70 dB under the voice), ``remove_noise`` off, a live cepstral mean,
another level (x0.1, x3) or decoding the 22050 Hz sound without resampling changed nothing or little
(docs/speech.md, "Clean sound"). A floor of 25 dB read 93 of 108 right (20 dB: 84, and it misread a real
recording) and leaves noisier sound as it is: the 20 dB level and the real recordings read the same.

The confidence is a logistic regression (scikit-learn) over what the decodes say about themselves: the
acoustic cost per frame of the words (their mean and the worst word's), whether the second and the third
listener mean the same as the first, the utterance's SNR, its number of words and frames per word, and how reliable its least reliable word
has been (of the hypotheses that held the word on the fitting seeds, the share that were right: a heard
"three" was often a said "six"). It is fitted on synthetic speech (``isac bench speech --fit`` fits it on one
seed; the shipped ``confidence.json`` was fitted on seeds 1 and 3 together, their utterances decoded offline by
the agent's VAD and this recogniser, every listener asked, as ``--fit`` does: docs/speech.md).
"""

from __future__ import annotations

import json
import math
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .audio import noise_floor
from .grammar import SpeechGrammar, build_grammar, to_command_text, to_spoken

__all__ = ["Recognised", "Recogniser", "FittedConfidence", "FEATURES", "DEFAULT_PRONUNCIATIONS", "CONFIDENCE_FILE",
           "model_dir"]

#: words of the core lexicon the CMU dictionary lacks; " | " between a word's pronunciations ("ISAC" is said
#: as the name Isaac, or as the acronym reads, "eye-sack" or "ih-sack": espeak-ng says the last)
DEFAULT_PRONUNCIATIONS = {"isac": "AY Z AH K | AY S AE K | IH S AE K",
                          # case words a skill may have
                          "uppercase": "AH P ER K EY S", "lowercase": "L OW ER K EY S"}
CONFIDENCE_FILE = Path(__file__).with_name("confidence.json")
FEATURES = ("mean_cost", "worst_cost", "agree", "snr_db", "n_words", "frames_per_word", "reliability",
            "agree_third", "agree_fourth")
# the decoder's settings, chosen on the tuning seed (docs/speech.md): a whole utterance's cepstral mean
# (it is decoded once its end is known), no third lattice pass (it made ungrammatical endings), and a word
# insertion penalty that keeps "seven" from becoming "three and one"
_SETTINGS = {"cmn": "batch", "bestpath": False, "wip": 0.1}
_WARP = 1.1  # the second listener: the frequency axis compressed, as for a shorter vocal tract
#: the third listener, whose agreement is a feature of the confidence (the frequency axis stretched)
_THIRD_WARP = 0.9
#: the fourth listener, asked with the third: the frequency axis compressed further, as for a still shorter vocal
#: tract. On the dev seeds it heard en-us+f4's "five" that the other three heard "nine" alike (the most confident
#: misses, 0.974-0.981); with its agreement as a feature (fitted on seeds 1 and 3) the right hypotheses above the
#: most confident wrong one went from 21.6 / 18.4 % to 48.5 / 45.9 % (clean / 20 dB, docs/speech.md)
_FOURTH_WARP = 1.25
#: the listeners asked only after the first hypotheses were refused: off the path to the first answer
_MORE_WARPS = (1.2, 0.8)
#: at most this many new hypotheses are looked for after a no (the goal agent asks about three in all)
_MORE_WANTED = 3
#: every utterance is decoded no cleaner than this, dB SNR over its speech (white noise added to a cleaner one:
#: :func:`~isac_arch.speech.audio.noise_floor`, docs/speech.md "Clean sound")
FLOOR_DB = 25.0
#: the VAD's band SNR of an utterance stands this far over its SNR by power (white noise at 20 / 30 dB: VAD
#: median 26.2 / 35.9 dB, 36 utterances of dev seed 13): the SNR feature of a floored utterance is at most
#: FLOOR_DB + this
_VAD_OVER_POWER_DB = 6.0


def _write_dictionary(source: Path, words: set[str], out: Path) -> None:
    """The entries of the pronouncing dictionary ``source`` for ``words`` (every pronunciation: ``word``,
    ``word(2)``, ...), in its order, to ``out``."""
    with open(source, encoding="utf-8") as f, open(out, "w", encoding="utf-8") as o:
        for line in f:
            head = line.split(" ", 1)[0]
            if head.split("(", 1)[0] in words:
                o.write(line)


def model_dir() -> Path:
    from pocketsphinx import get_model_path

    return Path(get_model_path()) / "en-us"


@dataclass
class Recognised:
    """What the recogniser heard in one utterance."""

    words: str  # the recogniser's words ("write six thirty millimetres tall"); "" for nothing
    text: str  # as the parser takes them ("write six 30 millimetres tall")
    confidence: float
    alternatives: list[tuple[str, float]] = field(default_factory=list)  # (text, score per frame), best first
    features: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    #: whether the second listener was asked (else ``agree`` is assumed, and there is no runner-up yet)
    second: bool = True


class Recogniser:
    """Decode 16 kHz int16 utterances against the grammar of ``lexicon``.

    ``meaning(text)`` says what a text would make the robot do (e.g. its parsed goals, or None if it does not
    parse); two hypotheses are different ones when their meanings differ."""

    def __init__(self, lexicon: dict[str, list[dict[str, Any]]], *,
                 meaning: Callable[[str], Any] | None = None,
                 pronunciations: dict[str, str] | None = None, confidence_file: Path | None = CONFIDENCE_FILE,
                 settings: dict[str, Any] | None = None, jsgf: str | None = None, floor_db: float | None = FLOOR_DB):
        """``jsgf``: decode against this grammar instead of the lexicon's (the real recordings of
        pocketsphinx-testdata say things no skill's lexicon holds: "go forward ten meters"). ``floor_db``: the
        cleanest SNR an utterance is decoded at (None: as it comes)."""
        from pocketsphinx import Decoder

        md = model_dir()
        self.meaning = meaning or (lambda t: t)
        self.floor_db = floor_db
        prons = {**DEFAULT_PRONUNCIATIONS, **{k.lower(): v for k, v in (pronunciations or {}).items()}}
        # lm=None: the grammar's search only; the default trigram language model (27 MB, ~45 MB loaded in each
        # decoder) is never searched
        kw = {"hmm": str(md / "en-us"), "dict": str(md / "cmudict-en-us.dict"), "loglevel": "FATAL", "lm": None,
              **_SETTINGS, **(settings or {})}
        self._prons = prons
        self._more: list[Any] = []
        full = Decoder(**kw)  # the whole pronouncing dictionary: which words of the lexicon can be said
        self._words(full)
        self.grammar: SpeechGrammar = build_grammar(lexicon, lambda w: full.lookup_word(w) is not None)
        if jsgf is not None:
            self.grammar = SpeechGrammar(jsgf)
        else:
            # every decoder that searches the grammar needs the pronunciations of its words only: the CMU
            # dictionary's 135,000 words cost each one ~20 MB and ~0.4 s to load
            self._dict_dir = tempfile.TemporaryDirectory(prefix="isac-speech-dict-")
            small = Path(self._dict_dir.name) / "grammar.dict"
            _write_dictionary(Path(kw["dict"]), self.grammar.words, small)
            kw["dict"] = str(small)
            del full
            full = Decoder(**kw)
            self._words(full)
        self._kw = kw
        second = Decoder(**kw, warp_type="inverse_linear", warp_params=str(_WARP))
        third = Decoder(**kw, warp_type="inverse_linear", warp_params=str(_THIRD_WARP))
        fourth = Decoder(**kw, warp_type="inverse_linear", warp_params=str(_FOURTH_WARP))
        for d in (second, third, fourth):
            self._words(d)
        self.decoders = [full, second, third, fourth]
        d0 = self.decoders[0]
        for d in self.decoders:
            d.add_jsgf_string("isac", self.grammar.jsgf)
            d.activate_search("isac")
        self.logmath = d0.get_logmath()
        self._lock = threading.Lock()
        #: object word -> the other objects of its skill that the grammar has (the words a misheard one may be)
        self._siblings: dict[str, list[str]] = {}
        if jsgf is None:
            by_skill: dict[str, set[str]] = {}
            for w, ms in lexicon.items():
                for m in ms:
                    if m.get("category") == "object" and m.get("skill") and w in self.grammar.words:
                        by_skill.setdefault(m["skill"], set()).add(w)
            for ws in by_skill.values():
                for w in ws:
                    self._siblings.setdefault(w, [])
                    self._siblings[w] = sorted(set(self._siblings[w]) | (ws - {w}))
        #: the characters a spelled word is said in, where the grammar has them (a skill that spells)
        spells = "<character> =" in self.grammar.jsgf
        self._alphabet = {w for w in self.grammar.words if len(w) == 1} if spells else set()
        for c in self._alphabet:
            self._siblings.setdefault(c, sorted(self._alphabet - {c}))
        self.model, self.reliability = _load_confidence(confidence_file)

    def _words(self, d: Any) -> None:
        for w, p in self._prons.items():
            if d.lookup_word(w) is None:
                alts = [a.strip() for a in p.split("|") if a.strip()]
                for k, a in enumerate(alts):
                    d.add_word(w if k == 0 else f"{w}({k + 1})", a, k == len(alts) - 1)

    def more(self, pcm: np.ndarray, known: list[str]) -> list[str]:
        """Other hypotheses of an utterance, each of a meaning none of ``known`` has, best first, at most
        three: asked for after the first hypotheses were refused. In order: the second listener (it may have
        been skipped), the third (warp 0.9), the best two of the heard words with one object word changed
        (a decode against a grammar of just those), then two more listeners (1.2, 0.8). The order was chosen
        on development seeds of the benchmark (docs/speech.md)."""
        from pocketsphinx import Decoder

        if not self._more:  # made on first use: most utterances never need them
            for w in _MORE_WARPS:
                d = Decoder(**self._kw, warp_type="inverse_linear", warp_params=str(w))
                self._words(d)
                d.add_jsgf_string("isac", self.grammar.jsgf)
                d.activate_search("isac")
                self._more.append(d)
        seen = [self.meaning(t) for t in known]
        out: list[str] = []
        raw = self._sound(pcm).tobytes()

        def offer(words: str) -> None:
            t = to_command_text(words) if words else ""
            m = self.meaning(t) if t else None
            if m is not None and m not in seen:
                seen.append(m)
                out.append(t)

        with self._lock:
            for d in self.decoders[1:3]:  # the second and third (the fourth only tells the confidence)
                offer(self._decode(d, raw)["words"])
            if len(out) < _MORE_WANTED and known:
                for words in self._substitutes(raw, self._said(known[0]), 2):
                    offer(words)
            for d in self._more:
                if len(out) >= _MORE_WANTED:
                    break
                offer(self._decode(d, raw)["words"])
        return out[:_MORE_WANTED]

    def _said(self, text: str) -> str:
        """A command's text as the recogniser said it: numbers in words, a spelled word in its characters."""
        out: list[str] = []
        for t in to_spoken(text).split():
            spelled = self._alphabet and t not in self.grammar.words and all(c in self._alphabet for c in t)
            out += list(t) if spelled else [t]
        return " ".join(out)

    def _substitutes(self, raw: bytes, words: str, n: int) -> list[str]:
        """The ``n`` best of ``words`` with one object word (or spelled character) changed for another of its skill
        (or another character), best first: the
        first listener decodes the utterance against a grammar of just those (a near miss, "print three"
        for a said "print six", is the best of them far more often than any other listener's hypothesis)."""
        toks = words.split()
        d, out = self.decoders[0], []
        if not all(d.lookup_word(t) is not None for t in toks):  # a word the recogniser cannot say
            return out
        cands = [" ".join([*toks[:i], o, *toks[i + 1:]]) for i, t in enumerate(toks) for o in self._siblings.get(t, [])]
        try:
            while cands and len(out) < n:
                d.add_jsgf_string("near", "#JSGF V1.0;\ngrammar near;\npublic <near> = "
                                  + " | ".join(f"( {c} )" for c in cands) + ";\n")
                d.activate_search("near")
                w = self._decode(d, raw)["words"]
                if not w or w not in cands:
                    break
                out.append(w)
                cands.remove(w)
        finally:
            d.activate_search("isac")
        return out

    # -- decoding ---------------------------------------------------------------------------------------
    def _sound(self, pcm: np.ndarray) -> np.ndarray:
        """What the listeners hear of an utterance: no cleaner than ``floor_db`` (a synthesiser's digital
        silence and spectral valleys are far from any recording the acoustic model knows)."""
        pcm = np.asarray(pcm, dtype=np.int16)
        return pcm if self.floor_db is None else noise_floor(pcm, self.floor_db)

    def _decode(self, d: Any, raw: bytes) -> dict[str, Any]:
        d.start_utt()
        d.process_raw(raw, full_utt=True)
        d.end_utt()
        h = d.hyp()
        nf = max(1, d.n_frames())
        if h is None or not h.hypstr:
            return {"words": "", "frames": nf}
        costs = []
        for s in d.seg():
            if s.start_frame < 0 or s.word.startswith(("<", "[", "(")):
                continue
            n = max(1, s.end_frame - s.start_frame + 1)
            costs.append((-self.logmath.log(max(s.ascore, 1e-300)) / 1e4 / n, n))
        score = self.logmath.log(max(h.score, 1e-300)) / 1e4 / nf
        return {"words": h.hypstr, "score": score, "costs": costs, "frames": nf}

    def recognise(self, pcm: np.ndarray, snr_db: float = float("nan"), *,
                  second_below: float | None = None) -> Recognised:
        """Decode one utterance (16 kHz mono int16, with some silence around the words).

        ``second_below``: the second listener is skipped when the confidence would stay below this even if it
        agreed (the robot will ask whatever it hears: its runner-up is asked for only after a no); None: it
        always listens."""
        pcm = self._sound(pcm)
        raw = pcm.tobytes()
        if self.floor_db is not None:  # what the listeners heard: no cleaner than the floor
            cap = self.floor_db + _VAD_OVER_POWER_DB
            snr_db = cap if math.isnan(snr_db) else min(snr_db, cap)
        with self._lock:  # a decoder is one search at a time
            a = self._decode(self.decoders[0], raw)
        seconds = len(pcm) / 16000.0
        fallback = not a["words"] or self.meaning(to_command_text(a["words"])) is None
        if fallback:
            # the first listener reached no end of the grammar (or nothing that parses): what the second heard
            # is the hypothesis, and the two did not agree
            with self._lock:
                b = self._decode(self.decoders[1], raw)
            if b["words"] and self.meaning(to_command_text(b["words"])) is not None:
                a = b
        if not a["words"]:
            return Recognised("", "", 0.0, seconds=seconds)
        text = to_command_text(a["words"])
        mine = self.meaning(text)
        costs = a["costs"] or [(0.0, 1)]
        per = [c for c, _ in costs]
        f = {"mean_cost": float(sum(c * n for c, n in costs) / sum(n for _, n in costs)),
             "worst_cost": float(max(per)),
             "agree": 1.0,
             "snr_db": float(np.clip(snr_db, -10.0, 40.0)) if math.isfinite(snr_db) else 40.0,
             "n_words": float(len(a["words"].split())),
             "frames_per_word": float(sum(n for _, n in costs) / max(1, len(costs))),
             "reliability": word_reliability(text, self.reliability)}
        if mine is None:
            return Recognised(a["words"], text, 0.0, [], f, seconds)
        f["agree_third"] = f["agree_fourth"] = 1.0  # until the third and fourth listeners are asked
        if fallback:
            f["agree"] = f["agree_third"] = f["agree_fourth"] = 0.0
            return Recognised(a["words"], text, self.confidence(f), [], f, seconds)
        best_case = self.confidence(f)
        if second_below is not None and best_case < second_below:
            return Recognised(a["words"], text, best_case, [], f, seconds, second=False)
        with self._lock:
            b = self._decode(self.decoders[1], raw)
        alternatives: list[tuple[str, float]] = []
        other = self.meaning(to_command_text(b["words"])) if b["words"] else None
        if other is not None and other != mine:
            alternatives.append((to_command_text(b["words"]), b["score"]))
        f["agree"] = float(other == mine)
        if second_below is None or self.confidence(f) >= second_below:
            # the third and fourth listeners may still turn it into a question (they are skipped where the robot
            # asks anyway)
            for key, d in (("agree_third", self.decoders[2]), ("agree_fourth", self.decoders[3])):
                with self._lock:
                    c = self._decode(d, raw)
                f[key] = float(bool(c["words"]) and self.meaning(to_command_text(c["words"])) == mine)
        return Recognised(a["words"], text, self.confidence(f), alternatives, f, seconds)

    def confidence(self, f: dict[str, float]) -> float:
        """P(heard right) from the features, by the fitted model (without one: agreement of the two decodes
        only, which is not calibrated)."""
        if self.model is None:
            return 0.5 if f["agree"] else 0.1
        return float(self.model.predict_proba(np.array([[f[k] for k in FEATURES]]))[0, 1])


def word_reliability(text: str, table: dict[str, float]) -> float:
    """The least reliable word of ``text`` by ``table`` (word -> share of right hypotheses that held it);
    a word the table does not have counts as a coin toss."""
    return float(min((table.get(w, 0.5) for w in text.split()), default=0.5))


def reliability_table(rows: list[tuple[str, bool]], leave_out: int | None = None) -> dict[str, float]:
    """word -> (right + 1) / (held + 2) over (heard text, heard right) rows; ``leave_out``: without that row
    (a row's own feature must not have seen it)."""
    right: dict[str, int] = {}
    held: dict[str, int] = {}
    for i, (text, ok) in enumerate(rows):
        if i == leave_out:
            continue
        for w in set(text.split()):
            held[w] = held.get(w, 0) + 1
            right[w] = right.get(w, 0) + int(ok)
    return {w: (right[w] + 1.0) / (held[w] + 2.0) for w in held}


class FittedConfidence:
    """The shipped confidence model, applied: standardised features, then a logistic regression (what
    :func:`fit_confidence` fitted with scikit-learn's ``make_pipeline(StandardScaler(), LogisticRegression())``).

    Applying it is two lines of numpy, so the decoder's process loads no scikit-learn (~60 MB) for it:
    ``predict_proba`` is the pipeline's, to the last bit of the arithmetic (a test holds them equal).
    """

    def __init__(self, mean: np.ndarray, scale: np.ndarray, coef: np.ndarray, intercept: float):
        self.mean_, self.scale_ = np.asarray(mean, float), np.asarray(scale, float)
        self.coef_, self.intercept_ = np.asarray(coef, float).reshape(-1), float(intercept)
        self.classes_ = np.array([0, 1])

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """P(heard wrong), P(heard right) of each row of ``X``, array of shape (n_samples, len(FEATURES))."""
        z = ((np.asarray(X, float) - self.mean_) / self.scale_) @ self.coef_ + self.intercept_
        p = 1.0 / (1.0 + np.exp(-z))  # the logistic function, as scikit-learn's binary predict_proba
        return np.column_stack([1.0 - p, p])


def _load_confidence(path: Path | None) -> tuple[FittedConfidence | None, dict[str, float]]:
    """The shipped logistic regression, from its fitted parameters (JSON, not a pickle: nothing executable is
    loaded from a file), and the words' reliability table."""
    if path is None or not Path(path).exists():
        return None, {}
    d = json.loads(Path(path).read_text())
    if list(d["features"]) != list(FEATURES):
        raise ValueError(f"{path}: fitted on features {d['features']}, this recogniser computes {FEATURES}: "
                         "fit it again (isac bench speech --fit)")
    model = FittedConfidence(d["mean"], d["scale"], d["coef"], d["intercept"])
    return model, {str(k): float(v) for k, v in d.get("reliability", {}).items()}


def fit_confidence(rows: list[tuple[dict[str, float], str, bool]], path: Path = CONFIDENCE_FILE,
                   meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """Fit the confidence model on (features, heard text, heard right) and write it to ``path``. Each row's
    reliability feature comes from the table of the other rows (leave one out)."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    texts = [(t, ok) for _, t, ok in rows]
    feats = [{**f, "reliability": word_reliability(t, reliability_table(texts, leave_out=i))}
             for i, (f, t, _) in enumerate(rows)]
    X = np.array([[f[k] for k in FEATURES] for f in feats])
    y = np.array([int(ok) for _, _, ok in rows])
    if len(set(y)) < 2:
        raise ValueError("the fit needs utterances heard right and wrong")
    pipe = make_pipeline(StandardScaler(), LogisticRegression(C=1.0, max_iter=1000))
    pipe.fit(X, y)
    sc, lr = pipe[0], pipe[1]
    d = {"features": list(FEATURES), "mean": sc.mean_.tolist(), "scale": sc.scale_.tolist(),
         "coef": lr.coef_[0].tolist(), "intercept": float(lr.intercept_[0]), "n": int(len(y)),
         "n_right": int(y.sum()), "reliability": reliability_table(texts), **(meta or {})}
    Path(path).write_text(json.dumps(d, indent=1) + "\n")
    d["fitted_confidence"] = pipe.predict_proba(X)[:, 1].tolist()
    return d
