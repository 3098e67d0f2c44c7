"""The writing skill: learns to write digits from demonstrations, and learns what it wrote.

It plugs into isac-arch through the public skill interface only (entry point ``isac_arch.skills``), on the
handwriting library's skill base (:class:`isac_handwriting.skill.HandwritingSkill`: the learning stages, the
regeneration, the planner on the page's lines, the judgement of the ink).

Learning stage (paper, Section 3.2, Figure 2): from the episode's theta_s (N x (n_joints + 1): the body's joint
angles and time) and contact percepts,
- the knowledge model: original ISOMAP of the ink samples (eq. 1–4), normalised to [0, 1]^2, recognised
  (templates + the paper's Tesseract reading) to label the demonstration with its meaning;
- the motion model: modified ISOMAP with temporal neighbours (eq. 5), a GP x = f(t) per latent dimension
  (eq. 14–20), the RBF map theta = W Phi(x) (eq. 7–13) and a DMP (eq. 22–26).
Generation stage (Section 3.3): the GP is queried over time (eq. 19–20), W Phi(z) gives joint angles
(eq. 21, 28), forward kinematics the pen path (eq. 29); a DMP on the pen path places it at the next free
space of the page, at the asked size and speed; the routine loop's tracker (eq. 30–38) writes it.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel, Field

from isac_arch.language import CommandError
from isac_arch.skills import Episode, Goal, Learned, Plan, Rehearsal, Verdict
from isac_handwriting.skill import WRITE_ACTIONS, HandwritingSkill, embed_full, observed_strokes

if TYPE_CHECKING:
    from isac_arch.skills import MemoryView

    from .recognition import MemoryReader, Recogniser

# The learning, recognition and kinematics modules (scikit-learn, MuJoCo: a second of CPU to import) are imported
# where they are used: the goal and speech agents load this class for its lexicon only, in every group started

__all__ = ["WritingSkill", "WritingModelMeta", "NUMBER_WORDS", "MAX_DIGITS", "read_number"]

NUMBER_WORDS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine")
_TEENS = ("ten", "eleven", "twelve", "thirteen", "fourteen", "fifteen", "sixteen", "seventeen", "eighteen",
          "nineteen")
_TENS = {w: 10 * k for k, w in enumerate(("twenty", "thirty", "forty", "fifty", "sixty", "seventy", "eighty",
                                          "ninety"), start=2)}
#: a number said in words below a hundred, alone or before its ones ("twenty" of "twenty six")
_BELOW_20 = {**{w: k for k, w in enumerate(NUMBER_WORDS)}, **{w: 10 + k for k, w in enumerate(_TEENS)}}
#: the scales above a hundred, each said after the number of it ("two thousand")
_SCALES = {"thousand": 10**3, "million": 10**6, "billion": 10**9}
_SIGNS = ("minus", "negative")
#: the most digits one number may have (a longer one is refused: a pasted page is not a number)
MAX_DIGITS = 24
_ACCEPTED = ("I write whole numbers from 0 up, in digits or in words: 'write 12', 'write twelve', "
             "'write one hundred and five'")


def _under_100(t: list[str], j: int) -> tuple[int, int] | None:
    """0-99 said in words at ``t[j]`` ("seven", "twelve", "twenty", "twenty six"): (value, next index)."""
    w = t[j] if j < len(t) else ""
    if w in _BELOW_20:
        return _BELOW_20[w], j + 1
    if w in _TENS:
        v = _TENS[w]
        nxt = t[j + 1] if j + 1 < len(t) else ""
        if _BELOW_20.get(nxt, 0) in range(1, 10):
            return v + _BELOW_20[nxt], j + 2
        return v, j + 1
    return None


def _under_1000(t: list[str], j: int) -> tuple[int, int] | None:
    """0-999 said in words ("five", "a hundred", "one hundred and five", "eleven hundred"): (value, next index).

    The "and" after "hundred" is the number's when a number below a hundred follows it that no "hundred" follows
    ("one hundred and two hundred" is two numbers)."""
    if j < len(t) and t[j] == "a" and j + 1 < len(t) and t[j + 1] in ("hundred", *_SCALES):
        first: tuple[int, int] | None = (1, j + 1)
    elif j < len(t) and t[j] == "hundred":
        first = (1, j)  # "hundred and five"
    else:
        first = _under_100(t, j)
    if first is None:
        return None
    v, k = first
    if k < len(t) and t[k] == "hundred" and v > 0:
        v, k = 100 * v, k + 1
        m = k + 1 if k < len(t) and t[k] == "and" else k
        rest = _under_100(t, m)
        if rest is not None and rest[0] > 0 and not (rest[1] < len(t) and t[rest[1]] == "hundred"):
            v, k = v + rest[0], rest[1]
    return v, k


def _in_words(t: list[str]) -> tuple[int, int] | None:
    """A whole number said in words at the start of ``t``: (value, tokens taken), or None.

    Groups below a thousand, each followed by a scale smaller than the one before ("two million three hundred
    thousand and five"); the "and" before the last group is the number's when that group is below a hundred
    and no scale follows it ("two thousand and twenty six"), else it joins two numbers."""
    total, j, last = 0, 0, None
    while True:
        g = _under_1000(t, j)
        if g is None:
            break
        v, k = g
        scale = _SCALES.get(t[k]) if k < len(t) else None
        if scale is not None and v > 0 and (last is None or scale < last):
            total, j, last = total + v * scale, k + 1, scale
            if j + 1 < len(t) and t[j] == "and":  # "two thousand and twenty six"
                tail = _under_100(t, j + 1)
                if tail is not None and tail[0] > 0 and not (tail[1] < len(t) and (t[tail[1]] in _SCALES
                                                                                      or t[tail[1]] == "hundred")):
                    return total + tail[0], tail[1]
            continue
        if scale is not None:  # "two thousand five thousand": the second is a number of its own
            break
        return total + v, k
    return (total, j) if last is not None else None


def _digits(t: list[str]) -> tuple[str, int]:
    """A whole number in digits at the start of ``t``, a thousands' comma kept out ("1,000"): (digits, taken)."""
    out, j = t[0], 1
    if len(t[0]) <= 3:
        while j + 1 < len(t) and t[j] == "," and len(t[j + 1]) == 3 and t[j + 1].isdigit():
            out, j = out + t[j + 1], j + 2
    return out, j


def _unwritable(words: list[str]) -> str | None:
    """What makes the number at the start of ``words`` one this skill does not write ("the signed number -3",
    "the decimal number two point five"), or None."""
    w = words[0]
    if w[:1] in "+-" and w[1:2].isdigit():
        return f"the signed number {w}"
    if w in _SIGNS and len(words) > 1 and (words[1][:1].isdigit() or _in_words(words[1:]) is not None):
        return f"the signed number {w} {words[1]}"
    if w[:1].isdigit() and not w.isdigit():
        return f"the decimal number {w}"
    said = _in_words(words)
    k = said[1] if said is not None else 0
    if said is not None and k + 1 < len(words) and words[k] == "point" \
            and (words[k + 1] in _BELOW_20 or words[k + 1].isdigit()):
        return f"the decimal number {' '.join(words[:k + 2])}"
    return None


def read_number(words: list[str]) -> tuple[str, int] | None:
    """The writing skill's phrase reader (:func:`isac_arch.language.parse_command`): a whole number, in digits
    ("12", "2026", "1,000") or in words ("twelve", "one hundred and five", "two thousand and twenty six"), at
    the start of ``words`` (the command's lower-cased tokens), as its digits and the tokens it took.

    A signed number ("-3", "minus three") and a decimal one ("2.5", "two point five") are refused (a
    :class:`~isac_arch.language.CommandError` ``bad_number``, one line saying what is written), and so is one of
    more than :data:`MAX_DIGITS` digits. Two numbers in a row are two ("one two three", "1 2 3"): only the words
    of one number make one; a year said in pairs ("twenty twenty six") is two numbers too."""
    if not words:
        return None
    why = _unwritable(words)
    if why is not None:
        raise CommandError(f"I cannot write {why}: {_ACCEPTED}", code="bad_number")
    if words[0].isdigit():
        got: tuple[str, int] | None = _digits(words)
    else:
        said = _in_words(words)
        got = None if said is None else (str(said[0]), said[1])
    if got is not None and len(got[0]) > MAX_DIGITS:
        raise CommandError(f"I cannot write a number of {len(got[0])} digits: at most {MAX_DIGITS} ({_ACCEPTED})",
                           code="bad_number")
    return got





class WritingModelMeta(BaseModel):
    """What the writing skill stores in procedural memory beside the arrays of a behaviour model."""

    version: int = 1
    knowledge: dict[str, Any] = Field(description="KnowledgeModel.to_state() params")
    motion: dict[str, Any] = Field(description="MotionModel.to_state() params")
    n_samples: int
    duration_s: float
    recognised: dict[str, Any] = Field(description="each recogniser's reading, per orientation")
    timings_ms: dict[str, float]
    pen_dmp: dict[str, Any] | None = Field(None, description="DMP.to_state() params of the pen path's DMP, world "
                                           "mm; None in models stored before it was kept (fitted when planned)")



def _png(img: np.ndarray) -> bytes:
    import cv2  # where a picture is made: the agents that read the skill's lexicon load no OpenCV

    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("could not encode a PNG")
    return buf.tobytes()



def _latent_picture(x: np.ndarray, size: int = 160) -> np.ndarray:
    """The motion model's latent trajectory (the paper's Figure 14) as a small picture."""
    import cv2

    img = np.full((size, size, 3), 255, np.uint8)
    m = 10
    p = np.c_[m + x[:, 0] * (size - 2 * m), size - m - x[:, 1] * (size - 2 * m)].astype(np.int32)
    n = len(p)
    for i in range(n - 1):
        c = int(200 * i / max(n - 1, 1))
        cv2.line(img, tuple(map(int, p[i])), tuple(map(int, p[i + 1])), (c, 60, 255 - c), 2, cv2.LINE_AA)
    cv2.circle(img, tuple(map(int, p[0])), 4, (0, 160, 0), -1)
    return img



def _faithful(ink: list[np.ndarray], planned: list[np.ndarray], near_mm: float = 0.5, share: float = 0.95) -> bool:
    """Whether the ink is the planned pen-down path (page mm, the same frame): each within ``near_mm`` of the
    other on at least ``share`` of its length, sampled every 0.2 mm (the pen touches a little before and after
    a stroke's planned samples: ~2 mm of a 40 mm digit's ink lies beyond them)."""
    from isac_handwriting.ink import nearest_mm, resample_strokes

    A, B = resample_strokes([s for s in ink if len(s)]), resample_strokes([s for s in planned if len(s)])
    if len(A) < 2 or len(B) < 2:
        return False
    return bool(np.mean(nearest_mm(B, A) <= near_mm) >= share and np.mean(nearest_mm(A, B) <= near_mm) >= share)



class WritingSkill(HandwritingSkill):
    name = "writing"
    version = "0.1.0"
    description = ("Learns to write digits from kinesthetic demonstrations (two ISOMAPs, GP, RBF map, DMP) "
                   "and labels them by recognising what was written (templates + Tesseract).")
    lexicon = {
        "action": dict(WRITE_ACTIONS),
        "object": {**{str(i): [w, str(i)] for i, w in enumerate(NUMBER_WORDS)}, "10": ["ten", "10"]},
        # any other whole number, in digits or in words, is one object: its digits ("105")
        "phrase": {"number": ["isac_skill_writing.skill:read_number"]},
        # "the number twelve" is this skill's ("the word twelve" the letters'); "the" is both skills'
        "filler": {"the": ["the"], "number": ["number", "numbers", "digit", "digits"]},
    }
    episode_kinds = ("demonstration",)
    model_schema = WritingModelMeta
    observers = ("page",)  # the ink on the page (isac_handwriting.page:PageObserver)
    #: what its memory reading reads of a stored model: the knowledge model's embedding and the contact
    memory_arrays = ("km.embedding01_", "contact")

    def __init__(self, config: dict[str, Any] | None = None, *, body: Any = None):
        super().__init__(config, body=body)
        c = self.config
        self.use_tesseract = bool(c.get("use_tesseract", True))
        self.threshold = c.get("threshold")
        self._recogniser: Recogniser | None = None
        #: reading with memory (issue 28): where the person's models are placed and how much their vote weighs
        self.memory_space = str(c.get("memory_space", "reader"))
        self.memory_weight = float(c.get("memory_weight", 1.0))
        self.memory_alpha = float(c.get("memory_alpha", 0.05))
        self.memory_bandwidth = c.get("memory_bandwidth")
        self._memory_reader: MemoryReader | None = None
        self._memory: MemoryView | None = None

    @property
    def recogniser(self) -> Recogniser:
        if self._recogniser is None:
            from isac_skill_writing.recognition import Recogniser

            self._recogniser = Recogniser(use_tesseract=self.use_tesseract, threshold=self.threshold)
        return self._recogniser

    @property
    def memory_reader(self) -> MemoryReader:
        """The reader of the person's labelled models (its places of stored models kept for the skill's life)."""
        if self._memory_reader is None:
            from isac_skill_writing.recognition import MemoryReader

            self._memory_reader = MemoryReader(self.recogniser, space=self.memory_space,
                                               bandwidth=self.memory_bandwidth, weight=self.memory_weight,
                                               alpha=self.memory_alpha)
        return self._memory_reader

    def use_memory(self, view: MemoryView | None) -> None:
        """The skill's memory hook (:data:`isac_arch.skills.MEMORY_HOOK`): the next :meth:`learn` reads the
        demonstration with the teaching person's labelled models of ``view`` beside the general readers
        (:class:`~isac_skill_writing.recognition.MemoryReader`); None: with the general readers alone."""
        self._memory = view

    # ------------------------------------------------------------------------------------ learning
    def learn(self, episode: Episode) -> Learned:
        from isac_handwriting.reading import render_knowledge

        q, t, contact = self.check_episode(episode)
        reference = self.reference()  # cached per body: built once, not timed with the model
        t0 = time.perf_counter()
        # eq. (1)-(4), the ink only, oriented by the body's joint-space directions of the surface's axes
        km = self.learn_knowledge(q, contact, reference)
        t1 = time.perf_counter()
        mm, pen_dmp = self.learn_motion(t, q, contact)  # eq. (5), (7)-(26), and the pen path's DMP
        t2 = time.perf_counter()
        Y = embed_full(km.embedding01_, contact)
        rec = self.recogniser.recognise(Y, contact)
        memory = None
        if self._memory is not None:  # the person's own models beside the general readers
            rec, memory = self.memory_reader.read(Y, contact, rec, self._memory)
        t3 = time.perf_counter()
        kp, mp, dp, arrays = self.model_arrays(km, mm, pen_dmp, t, contact)
        ev = rec.template
        recognised = {
            "label": rec.label, "best": rec.best, "confidence": rec.confidence,
            "tesseract_consulted": rec.tesseract_consulted,
            "proba": [float(p) for p in rec.proba],
            "template": {"label": ev.label, "confidence": float(ev.confidence),
                         "orientation": int(ev.orientation), "per_orientation": list(ev.orientation_label),
                         "distance_per_orientation": [float(d) for d in ev.orientation_distance],
                         "nearest_writer": ev.nearest_writer},
            "tesseract": None if rec.tesseract is None else {
                "label": rec.tesseract.label, "confidence": float(rec.tesseract.confidence),
                "per_orientation": list(rec.tesseract.readings), "raw": list(rec.tesseract.raw)},
            "memory": None if memory is None else memory.to_meta(),
        }
        timings = {"knowledge_ms": (t1 - t0) * 1e3, "motion_ms": (t2 - t1) * 1e3,
                   "labelling_ms": (t3 - t2) * 1e3}
        meta = WritingModelMeta(knowledge=kp, motion=mp, n_samples=int(len(t)), duration_s=float(t[-1] - t[0]),
                                recognised=recognised, timings_ms=timings, pen_dmp=dp)
        figures = {
            "knowledge": _png(render_knowledge(Y, contact, size=160, dilate=2)),
            "motion": _png(_latent_picture(mm.x)),
        }
        evidence = {"template_label": ev.label, "tesseract_label": rec.tesseract_label, "best": rec.best,
                    "tesseract_consulted": rec.tesseract_consulted,
                    "memory_models": 0 if memory is None else memory.models,
                    "memory_disagrees": bool(memory is not None and memory.disagree),
                    "learning_ms": timings["knowledge_ms"] + timings["motion_ms"],
                    "labelling_ms": timings["labelling_ms"]}
        return Learned(label=rec.label, confidence=float(rec.confidence), meta=meta.model_dump(), arrays=arrays,
                       evidence=evidence, figures=figures)

    # ---------------------------------------------------------------------------------- generation
    def expand(self, goal: Goal) -> list[str]:
        """The digits of the number, side by side: "10" (said "ten") and "105" (said "one hundred and five")."""
        return list(goal.object) if goal.object.isdigit() and len(goal.object) > 1 else [goal.object]

    # ---------------------------------------------------------------------------------- assessment
    def read_ink(self, strokes: list[np.ndarray]) -> tuple[str | None, float]:
        """Read ink (page mm strokes, time order) as upright: label (None: too little ink) and confidence."""
        pts, pen = [], []
        for s in strokes:
            if len(pts):
                pts.append(0.5 * (pts[-1] + s[0]))
                pen.append(False)
            for p in s:
                pts.append(np.asarray(p, float))
                pen.append(True)
        if sum(pen) < 5:
            return None, 0.0
        # ink on the page is upright (page x right, y up): only the upright orientation (D4[0]) is a
        # reading of it; the other seven are what the knowledge model needs, not the page. Read by the
        # templates and the reader together, as a demonstration is labelled (without Tesseract): the templates
        # alone read a 4 of one writer as 3 and a 0 of another as 8, in the teacher's own demonstration as in
        # the ink, and the rehearsal refused two faithful writings in 100 (issue 13)
        rec = self.recogniser
        P, down = np.asarray(pts), np.asarray(pen)
        up = rec.template_.recognise(P, down, orientation=0)
        reader = getattr(rec, "reader_", None)
        if reader is None:
            return up.label, up.confidence
        r = rec.combine(up, None, reader_proba=reader.read(P, down))
        return r.best, r.confidence

    def assess(self, goal: Goal, plan: Plan, rehearsal: Rehearsal) -> Verdict:
        if rehearsal.problems:
            return Verdict(False, "; ".join(rehearsal.problems))
        labels = plan.meta.get("labels", [])
        parts = self.split_ink(plan, observed_strokes(rehearsal.observations))
        read = []
        for k, (lab, strokes) in enumerate(zip(labels, parts)):
            got, conf = self.read_ink(strokes)
            d = plan.meta["digits"][k] if k < len(plan.meta.get("digits", [])) else {}
            # the ink must read as the commanded digit; where a person corrected the robot's reading of the
            # demonstration, it must read as the robot read that demonstration: the writing reproduces the
            # taught shape, whose meaning the person gave
            ok = got == lab or (d.get("corrected") and got is not None and got == d.get("demo_read"))
            # and ink that is the planned path itself is the taught shape, however a reader takes it: a writer's
            # 5 written bar first with its bowl curled in reads as 8 by a hair (0.497 against 0.49), and the
            # rehearsal refused a faithful copy of it (coverage and precision 100 % of the teacher's path)
            faithful = bool(not ok and d.get("strokes_mm") and _faithful(strokes, d["strokes_mm"]))
            read.append({"commanded": lab, "read": got, "confidence": conf, "strokes": len(strokes),
                         "ok": bool(ok or faithful), "faithful_to_plan": faithful,
                         "corrected_model": bool(d.get("corrected"))})
        bad = [r for r in read if not r["ok"]]
        if bad:
            why = ", ".join(f"a {r['commanded']} that reads as {r['read']!r}" for r in bad)
            return Verdict(False, f"the ink would be {why}", {"read": read})
        return Verdict(True, "", {"read": read})
