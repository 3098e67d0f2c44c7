"""The letters skill: upper- and lower-case letters learned from demonstrations as the digits are, written as words.

Learning (the handwriting library's stages, shared with the digits, not copied): from a letter demonstration's joint angles and
contact alone, the knowledge model (original ISOMAP of the ink, aligned upright by the arm calibration) and the
motion model (temporal ISOMAP, GP, RBF map) with the pen path's DMP
(:meth:`~isac_handwriting.skill.HandwritingSkill.learn_knowledge`, :meth:`~isac_handwriting.skill.HandwritingSkill.learn_motion`
of the handwriting library's skill base). The knowledge model is read by
the :class:`~isac_skill_letters.reader.LetterReader` (52 letters); a reading under its threshold leaves the
model unlabelled (the robot asks). A letter whose two cases are one shape (``c``/``C``, ``o``/``O``, ...) is
labelled with the case the reader finds likelier, flagged ``case_settled: false``; the case of most of the
letters taught just before it settles it (a teacher teaching capitals, a word taught letter by letter), and a
person's correction always does (``isac memory relabel``).

Reading with memory (issue 28): given a view of the teaching person's labelled models (``use_memory``, the core's
:data:`~isac_arch.skills.MEMORY_HOOK`), the reader's probabilities are combined with the person's models as
nearest prototypes in the letter reader's own space (the library's :class:`~isac_handwriting.reading.MemoryReader`,
as the digits are): a relabel or a confirmation counts from the next demonstration on; where the person's own
near model names another letter than the reading, the robot asks.

Generation: "write cat", "write the word robot", "write ISAC", "write capital a" (the goal agent's free-word
slot and modifier words, from this skill's lexicon). A number is the writing skill's, in digits or in words
("write twelve" writes a 1 and a 2: its phrase reader takes it before the free word); this skill spells one only
after a cue word of its own ("write the word twelve": ``word``, ``letter``, ``letters`` are its fillers, and a
filler only one of the action's skills has gives it the next object). The word is laid out as a person writes it
(:mod:`isac_skill_letters.layout`): on a baseline, small letters at the x-height, ascenders and descenders
around it, capitals at the cap height, each letter as wide as its own ink and a letter's gap after it; a word
that does not fit the line goes to the next one whole. Each letter is its own learned movement (its DMP,
placed and scaled by the handwriting library's planner) and the letters are joined in order.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel, Field

from isac_arch.skills import Episode, Execution, Goal, Learned, Outcome, Plan, Rehearsal, SkillError, StoredModel, Verdict
from isac_handwriting.skill import WRITE_ACTIONS, HandwritingSkill, observed_strokes

from .alphabet import CASE_AMBIGUOUS, TWINS, in_case, is_letter
from .layout import plan_word

if TYPE_CHECKING:
    from isac_arch.skills import MemoryView
    from isac_handwriting.reading import MemoryReader

    from .reader import LetterReader

__all__ = ["LettersSkill", "LetterModelMeta"]

#: the bandwidth ``h`` of the memory's kernel in each of the letter reader's spaces (distances between unit
#: vectors): looked at on half of the development file's held-out capitals writers (7 writers, 828 letters,
#: replayed offline: a plateau of 0.927-0.938 over h 0.45-0.6, weight 1-2, pseudo-count 0.01-0.05; docs/letters.md)
MEMORY_BANDWIDTH: dict[str, float] = {"hidden": 0.45, "svm": 0.45, "features": 0.45}


class LetterModelMeta(BaseModel):
    """What the letters skill stores beside the arrays of a behaviour model (the handwriting library's layout of
    them, :meth:`~isac_handwriting.skill.HandwritingSkill.model_arrays`, so that its planner regenerates a letter as
    it does a digit)."""

    version: int = 1
    knowledge: dict[str, Any] = Field(description="KnowledgeModel.to_state() params")
    motion: dict[str, Any] = Field(description="MotionModel.to_state() params")
    pen_dmp: dict[str, Any] = Field(description="DMP.to_state() params of the pen path's DMP, world mm")
    n_samples: int
    duration_s: float
    recognised: dict[str, Any] = Field(description="the letter reader's reading: best, confidence, top letters")
    case_settled: bool = Field(description="False when the case of the label is the reader's guess (c/C ...)")
    case_from: str = Field(description="'shape', 'context' (the letters taught just before) or 'guess'")
    timings_ms: dict[str, float]


class LettersSkill(HandwritingSkill):
    name = "letters"
    version = "0.1.0"
    description = ("Letters a-z, A-Z and words: taught through the arm and labelled by the robot like the digits "
                   "(knowledge model read by a letter reader), written on a line with baseline and x-height.")
    lexicon = {
        "action": dict(WRITE_ACTIONS),  # the digits' verbs: the object says whose command it is
        "filler": {"the": ["the", "letter", "letters", "word"]},
        "modifier": {"case=upper": ["capital", "capitals", "uppercase", "upper"],
                     "case=lower": ["small", "lowercase", "lower"]},
        "free": {"word": [r"[A-Za-z]{1,24}"]},
    }
    episode_kinds = ("letter_demonstration",)
    model_schema = LetterModelMeta
    observers = ("page",)  # the handwriting library's PageObserver
    #: what its memory reading reads of a stored model: the knowledge model's embedding and the contact
    memory_arrays = ("km.embedding01_", "contact")

    def __init__(self, config: dict[str, Any] | None = None, *, body: Any = None):
        super().__init__(config, body=body)
        c = self.config
        self.reader_path = c.get("reader")
        self.threshold = c.get("threshold")
        #: a capital's height when the command gives no size, mm; small letters' x-height follows from it
        self.cap_height_mm = float(c.get("cap_height_mm", 16.0))
        self.context_n = int(c.get("context_letters", 3))
        self.check_reading = bool(c.get("check_reading", True))
        self._reader: LetterReader | None = None
        #: episode id -> "upper"/"lower" of the last letters read with their case certain (an episode learned again
        #: counts once)
        self._recent_case: dict[str, str] = {}
        #: reading with memory (issue 28): where the person's models are placed and how much their vote weighs
        self.memory_space = str(c.get("memory_space", "svm"))
        self.memory_weight = float(c.get("memory_weight", 1.0))
        self.memory_alpha = float(c.get("memory_alpha", 0.05))
        self.memory_bandwidth = c.get("memory_bandwidth")
        self.memory_new_letter_asks = bool(c.get("memory_new_letter_asks", True))
        self._memory_reader: MemoryReader | None = None
        self._memory: MemoryView | None = None
        #: the last knowledge model read and its features (Y, pen_down, x): the memory places it without again
        self._last_features: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        #: while a view is read: the cases of the person's letters in memory, oldest first (the context)
        self._memory_cases: list[str] | None = None

    # ------------------------------------------------------------------------------------ parts
    @property
    def reader(self) -> LetterReader:
        if self._reader is None:
            from .reader import DEFAULT_LETTER_READER, LetterReader

            self._reader = LetterReader.load(self.reader_path or DEFAULT_LETTER_READER)
        return self._reader

    @property
    def memory_reader(self) -> MemoryReader:
        """The reader of the person's labelled models (its places of stored models kept for the skill's life)."""
        if self._memory_reader is None:
            from isac_handwriting.reading import MemoryReader, ink_strokes, reader_features

            from .reader import LETTER_SPACES

            space = self.memory_space
            if space not in LETTER_SPACES:
                raise SkillError(f"letters memory_space: expected one of {', '.join(LETTER_SPACES)}, got {space!r}")
            reader = self.reader

            def embed(Y: np.ndarray, pen_down: np.ndarray) -> np.ndarray:
                last = self._last_features
                # the demonstration just read: its features once (they cost as much as the reader's reading)
                x = last[2] if last is not None and last[0] is Y and last[1] is pen_down else \
                    reader_features(ink_strokes(Y, pen_down))
                return reader.embed(x, space=space)

            h = self.memory_bandwidth if self.memory_bandwidth is not None else MEMORY_BANDWIDTH[space]
            self._memory_reader = MemoryReader([str(c) for c in reader.classes_], embed=embed, bandwidth=float(h),
                                               weight=self.memory_weight, alpha=self.memory_alpha)
        return self._memory_reader

    def use_memory(self, view: MemoryView | None) -> None:
        """The skill's memory hook (:data:`isac_arch.skills.MEMORY_HOOK`): the next :meth:`learn` reads the
        demonstration with the teaching person's labelled models of ``view`` beside the letter reader; None: with
        the letter reader alone."""
        self._memory = view

    def _threshold(self) -> float:
        return float(self.threshold) if self.threshold is not None else float(self.reader.threshold)

    # ------------------------------------------------------------------------------------ learning
    def read(self, Y: np.ndarray, pen_down: np.ndarray) -> dict[str, Any]:
        """The reader's reading of a knowledge model (Y (N, 2), pen_down (N,)): probabilities and the best."""
        from isac_handwriting.reading import ink_strokes, reader_features

        x = reader_features(ink_strokes(Y, pen_down))
        self._last_features = (Y, pen_down, x)
        p = self.reader.predict_proba(x[None])[0]
        return self._reading(p)

    def _reading(self, p: np.ndarray) -> dict[str, Any]:
        classes = [str(c) for c in self.reader.classes_]
        k = int(np.argmax(p))
        best = classes[k]
        # the shape's probability, whichever case: with its twin (c/C, I/l) when it has one
        both = float(p[k] + sum(p[i] for i, c in enumerate(classes) if c == TWINS.get(best)))
        top = np.argsort(p)[::-1][:3]
        return {"best": best, "p_best": float(p[k]), "p_either_case": both,
                "top": [[classes[i], float(p[i])] for i in top], "proba": [float(v) for v in p]}

    def _with_memory(self, Y: np.ndarray, contact: np.ndarray, reading: dict[str, Any],
                     view: MemoryView) -> tuple[dict[str, Any], Any, float | None]:
        """The reading combined with the person's models of ``view``, what they said (a
        :class:`~isac_handwriting.reading.MemoryReading`) and the share of their vote for a letter the reading
        does not name when it is a disagreement (None: none)."""
        mr = self.memory_reader
        models = view.models()
        self._memory_cases = ["upper" if m.label.isupper() else "lower" for m in models
                              if is_letter(m.label) and m.label not in TWINS]
        vote, memory = mr.vote(Y, contact, view, models=models)
        memory.general_best, memory.general_confidence = reading["best"], reading["p_best"]
        if vote is None:
            return reading, memory, None
        combined = self._reading(mr.combine(np.asarray(reading["proba"], float), vote))
        share = self.memory_disagreement(reading, combined, vote, {m.label for m in models})
        combined["general"] = {k: reading[k] for k in ("best", "p_best", "p_either_case", "top")}
        return combined, memory, share

    def memory_disagreement(self, general: dict[str, Any], combined: dict[str, Any], vote: np.ndarray,
                            taught: set[str]) -> float | None:
        """The share of the person's vote that makes the robot ask (None: it labels): a near model of the person
        names another letter than the combined reading (the library's disagreement test; a letter whose cases
        are one shape names both, the person's c is the reading's C), or the memory moved the reading to another
        letter than the letter reader's alone read, a letter the person never taught (``taught``: the labels of
        the person's models; either case), while no model of the person lies as near as their own letters do
        (a vote under the disagreement's): a first demonstration of a letter that lies somewhat near the
        person's model of another is no evidence against it (``memory_new_letter_asks``, default on)."""
        label = self.label_of(combined)[0]
        names = {combined["best"], TWINS.get(combined["best"]), label, TWINS.get(label) if label else None}
        share = self.memory_reader.disagreement(vote, [n for n in names if n])
        if share is not None or label is None or not self.memory_new_letter_asks:
            return share
        own = general["best"]
        if label.lower() == own.lower() or label == TWINS.get(own) or {own.lower(), own.upper()} & taught:
            return None
        k = [str(c) for c in self.reader.classes_].index(label)
        if vote[k] >= self.memory_reader.disagree_vote:  # a model of the person as near as their own letters lie
            return None
        return float(vote[k] / vote.sum()) if vote.sum() > 0 else 0.0

    def context_case(self) -> str | None:
        """The case of most of the last ``context_letters`` letters learned with a certain case, else None; while a
        memory view is read, of the person's last letters as they are labelled now (a person's correction or
        answer counts; a letter whose cases are one shape does not)."""
        recent = (self._memory_cases if self._memory_cases is not None
                  else list(self._recent_case.values()))[-self.context_n:]
        for case in ("upper", "lower"):
            if 2 * recent.count(case) > len(recent):
                return case
        return None

    def label_of(self, reading: dict[str, Any]) -> tuple[str | None, float, bool, str]:
        """The label (None: ask), its confidence, whether its case is certain, and what gave the case.

        The shape's probabilities are weighed with the case of the letters taught just before (a teacher teaches
        capitals, or a word, in a row): ``case_prior`` for that case, the rest for the other. A letter whose
        cases are one shape (:data:`~isac_skill_letters.alphabet.TWINS`) is as confident as its shape is, and
        takes the context's case, else the reader's guess; another letter's case is certain when the shape
        alone makes its other case unlikely.
        """
        classes = [str(c) for c in self.reader.classes_]
        p = np.asarray(reading["proba"], float)
        ctx = self.context_case()
        if ctx is not None:
            # 0.97: on the validation writers' pen paths in one-case sessions, exact 0.930 / 0.909 (capitals /
            # small) against 0.920 / 0.897 at 0.9, 0.933 / 0.911 at 0.99 (build_reader's reader, docs/letters.md)
            prior = float(self.config.get("case_prior", 0.97))
            p = p * np.array([prior if c.isupper() == (ctx == "upper") else 1.0 - prior for c in classes])
            p = p / p.sum()
        k = int(np.argmax(p))
        best = classes[k]
        if best in TWINS:
            conf = float(p[k] + p[classes.index(TWINS[best])])
            label = in_case(best, ctx == "upper") if ctx else best
            settled, why = False, ("context" if ctx else "guess")
        else:
            conf, label = float(p[k]), best
            other = best.swapcase()
            p_shape = np.asarray(reading["proba"], float)
            settled = p_shape[classes.index(other)] < 0.25 * p_shape[classes.index(best)]
            why = "shape" if best == reading["best"] else "context"
        if conf < self._threshold():
            return None, conf, False, why
        return label, conf, bool(settled), why

    def learn(self, episode: Episode) -> Learned:
        import cv2
        from isac_handwriting.reading import render_knowledge

        q, t, contact = self.check_episode(episode)
        reference = self.reference()  # the body's joint-space directions of its surface's axes
        t0 = time.perf_counter()
        km = self.learn_knowledge(q, contact, reference)
        t1 = time.perf_counter()
        mm, pen_dmp = self.learn_motion(t, q, contact)
        t2 = time.perf_counter()
        Y = np.zeros((len(t), 2))
        Y[contact] = km.embedding01_  # the ink's embedding at its own samples; pen-up samples are never drawn
        reading = self.read(Y, contact)
        memory = share = None
        try:
            if self._memory is not None:  # the person's own models beside the letter reader
                reading, memory, share = self._with_memory(Y, contact, reading, self._memory)
            label, conf, settled, why = self.label_of(reading)
        finally:
            self._memory_cases = None
        if share is not None:
            # the person's own model, as near as their demonstrations of one letter lie, names another letter than
            # the reading: the robot asks, its confidence no more than the share of the vote that is not it
            memory.disagree = True
            label, conf, settled = None, conf * (1.0 - share), False
        t3 = time.perf_counter()
        if label is not None and settled:
            self._recent_case.pop(episode.id, None)
            self._recent_case[episode.id] = "upper" if label.isupper() else "lower"
            for k in list(self._recent_case)[:-10]:
                del self._recent_case[k]
        if memory is not None:
            reading["memory"] = memory.to_meta()
        kp, mp, dp, arrays = self.model_arrays(km, mm, pen_dmp, t, contact)
        timings = {"knowledge_ms": (t1 - t0) * 1e3, "motion_ms": (t2 - t1) * 1e3, "labelling_ms": (t3 - t2) * 1e3}
        meta = LetterModelMeta(knowledge=kp, motion=mp, pen_dmp=dp, n_samples=len(t), duration_s=float(t[-1] - t[0]),
                               recognised=reading, case_settled=settled, case_from=why, timings_ms=timings)
        ok, png = cv2.imencode(".png", render_knowledge(Y, contact, size=160, dilate=2))
        figures = {"knowledge": png.tobytes()} if ok else {}
        evidence = {"best": reading["best"], "p_best": reading["p_best"], "p_either_case": reading["p_either_case"],
                    "case_from": why, "memory_models": 0 if memory is None else memory.models,
                    "memory_disagrees": bool(memory is not None and memory.disagree),
                    "learning_ms": timings["knowledge_ms"] + timings["motion_ms"],
                    "labelling_ms": timings["labelling_ms"]}
        return Learned(label=label, confidence=float(conf), meta=meta.model_dump(), arrays=arrays, evidence=evidence,
                       figures=figures)

    # ---------------------------------------------------------------------------------- generation
    def expand(self, goal: Goal) -> list[str]:
        """The letters of the word, in the case it was typed, or the case a modifier asks ("capital a")."""
        word = goal.object
        if not word or not all(is_letter(ch) for ch in word):
            raise SkillError(f"I write letters a-z and A-Z, not {word!r}")
        case = str(goal.modifiers.get("case", ""))
        return list(word.upper() if case == "upper" else word.lower() if case == "lower" else word)

    def stand_ins(self, label: str) -> list[str]:
        """A letter whose cases are one shape may be written from a model of its twin (the word settles the case:
        a model the robot labelled ``C`` writes the ``c`` of "cat", at the x-height)."""
        return [TWINS[label]] if label in TWINS else []

    def plan(self, goal: Goal, models: list[StoredModel], context: dict[str, Any]) -> Plan:
        letters = self.expand(goal)
        if len(models) != len(letters):
            have = {m.label for m in models} | {TWINS.get(str(m.label)) for m in models}
            lacking = ", ".join(dict.fromkeys(ch for ch in letters if ch not in have))
            raise SkillError(f"'{goal.words}' needs the letters {lacking} that I have not learned: teach them "
                             "(isac teach LETTER)")
        return plan_word(self, goal, letters, models, context, cap_height_mm=self.cap_height_mm,
                         config=self.config)

    # ---------------------------------------------------------------------------------- assessment
    def read_ink(self, strokes: list[np.ndarray]) -> dict[str, Any] | None:
        """The reader's reading of ink on the page (page mm strokes, time order, upright); None: too little."""
        from isac_handwriting.reading import MIN_INK_POINTS, reader_features

        strokes = [np.asarray(s, float) for s in strokes if len(s)]
        if sum(len(s) for s in strokes) < MIN_INK_POINTS:
            return None
        return self._reading(self.reader.predict_proba(reader_features(strokes)[None])[0])

    def read_back(self, plan: Plan, strokes: list[np.ndarray]) -> list[dict[str, Any]]:
        """Each planned letter's ink (the strokes whose middle falls in its column) read back."""
        letters = plan.meta.get("letters", [])
        parts: list[list[np.ndarray]] = [[] for _ in letters]
        for s in strokes:
            s = np.asarray(s, float)
            if len(s) and letters:
                xc, yc = float(s[:, 0].mean()), float(s[:, 1].mean())
                # the nearest letter's column, on the line the stroke is on
                k = int(np.argmin([abs(xc - 0.5 * (d["box_mm"][0] + d["box_mm"][2]))
                                   + (0.0 if d["line_y_mm"][0] <= yc < d["line_y_mm"][1] else 1e3) for d in letters]))
                parts[k].append(s)
        out = []
        for d, ink in zip(letters, parts):
            r = self.read_ink(ink)
            got = None if r is None else r["best"]
            want = d["label"]
            # a letter whose cases are one shape reads right in either case; one a person relabelled must read as
            # its demonstration did (the writing reproduces the taught shape, whose meaning the person gave)
            ok = got is not None and (got == want or TWINS.get(want) == got or got == d.get("demo_read"))
            out.append({"letter": want, "read": got, "ok": bool(ok), "strokes": len(ink),
                        "demo_read": d.get("demo_read"), "box_mm": d["box_mm"]})
        return out

    def assess(self, goal: Goal, plan: Plan, rehearsal: Rehearsal) -> Verdict:
        if rehearsal.problems:
            return Verdict(False, "; ".join(rehearsal.problems))
        read = self.read_back(plan, observed_strokes(rehearsal.observations))
        bad = [r for r in read if not r["ok"]]
        if bad and self.check_reading:
            why = ", ".join(f"a {r['letter']} that reads as {r['read']!r}" for r in bad)
            return Verdict(False, f"the ink would be {why}", {"read": read})
        return Verdict(True, "", {"read": read})

    def outcome(self, goal: Goal, plan: Plan, execution: Execution) -> Outcome:
        """The writing skill's judgement of the ink (every planned stroke there, the tracking, the page saved),
        and each letter read back from the page."""
        out = super().outcome(goal, plan, execution)
        read = self.read_back(plan, observed_strokes(execution.observations))
        out.data.update(read_back=read, read_ok=sum(r["ok"] for r in read), letters=len(read))
        return out

