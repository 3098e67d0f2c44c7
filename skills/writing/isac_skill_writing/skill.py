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

from isac_arch.skills import Episode, Goal, Learned, Plan, Rehearsal, Verdict
from isac_handwriting.skill import WRITE_ACTIONS, HandwritingSkill, embed_full, observed_strokes

if TYPE_CHECKING:
    from .recognition import Recogniser

# The learning, recognition and kinematics modules (scikit-learn, MuJoCo: a second of CPU to import) are imported
# where they are used: the goal and speech agents load this class for its lexicon only, in every group started

__all__ = ["WritingSkill", "WritingModelMeta", "NUMBER_WORDS"]

NUMBER_WORDS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine")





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
    }
    episode_kinds = ("demonstration",)
    model_schema = WritingModelMeta
    observers = ("page",)  # the ink on the page (isac_handwriting.page:PageObserver)

    def __init__(self, config: dict[str, Any] | None = None, *, body: Any = None):
        super().__init__(config, body=body)
        c = self.config
        self.use_tesseract = bool(c.get("use_tesseract", True))
        self.threshold = c.get("threshold")
        self._recogniser: Recogniser | None = None

    @property
    def recogniser(self) -> Recogniser:
        if self._recogniser is None:
            from isac_skill_writing.recognition import Recogniser

            self._recogniser = Recogniser(use_tesseract=self.use_tesseract, threshold=self.threshold)
        return self._recogniser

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
                    "learning_ms": timings["knowledge_ms"] + timings["motion_ms"],
                    "labelling_ms": timings["labelling_ms"]}
        return Learned(label=rec.label, confidence=float(rec.confidence), meta=meta.model_dump(), arrays=arrays,
                       evidence=evidence, figures=figures)

    # ---------------------------------------------------------------------------------- generation
    def expand(self, goal: Goal) -> list[str]:
        # "ten" is written as a 1 and a 0 side by side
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
