"""The base of the handwriting skills: learning a behaviour model from a demonstration, regenerating it, planning
it on a line of the page, judging what was written. The digits (``isac_skill_writing``) and the letters
(``isac_skill_letters``) are skills on it; it registers no skill itself.

Learning stage (paper, Section 3.2, Figure 2): from the episode's theta_s (N x 7) and contact percepts,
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

from isac_arch.skills import (
    Episode, Execution, Goal, ObserverAction, Outcome, Plan, Rehearsal, Skill, SkillError, StoredModel)

from .strokes import runs

if TYPE_CHECKING:
    from .models import DMP, KnowledgeModel, MotionModel

# The learning, recognition and kinematics modules (scikit-learn, MuJoCo: a second of CPU to import) are imported
# where they are used: the goal and speech agents load this class for its lexicon only, in every group started

__all__ = ["HandwritingSkill", "WRITE_ACTIONS", "embed_full", "observed_strokes"]

#: the verbs of a command to write (the lexicon's actions of every handwriting skill)
WRITE_ACTIONS: dict[str, list[str]] = {"write": ["write", "draw", "print"]}

#: arrays of a stored behaviour model, by prefix: ``km.`` knowledge model, ``mm.`` motion model, ``pd.`` the
#: pen path's DMP (fitted once when learned: the plan only generates from it)
_KM, _MM, _PD = "km.", "mm.", "pd."

def _clean_pen(pen: np.ndarray, *, max_gap: int = 2, min_run: int = 3) -> np.ndarray:
    """The pen state of a demonstration, as a writer means it: a contact lost for a sample or two inside a
    stroke (a bounce of the tablet-speed pen) is closed, a touch of fewer than ``min_run`` samples dropped."""
    pen = np.asarray(pen, bool).copy()
    for a, b in runs(~pen):
        if a > 0 and b < len(pen) and b - a <= max_gap:
            pen[a:b] = True
    for a, b in runs(pen):
        if b - a < min_run:
            pen[a:b] = False
    return pen


def _soft_landing(z: np.ndarray, pen: np.ndarray, k: int, z_down: float = 0.0, lift_min: float = 1.0,
                  k_lift: int = 2, hover: float = 1.0) -> np.ndarray:
    """The pen's height around each stroke: down to ``hover`` mm above the paper, then the last of the way
    to ``z_down`` over at most ``k`` samples with no speed at the paper, so it lands without bouncing (one
    minimum-jerk drop from the lift height reached the paper at ~100 mm/s and bounced); between strokes it
    rises at least ``lift_min`` mm, so no ink is drawn from one stroke to the next."""
    z = np.maximum(np.asarray(z, float), lift_min).copy()
    hover = min(hover, lift_min)

    def smooth(n: int) -> np.ndarray:  # minimum jerk from 0 to 1: arrives (and leaves) with no speed
        s = np.linspace(0.0, 1.0, n)
        return 10 * s**3 - 15 * s**4 + 6 * s**5

    def ease(i0: int, i1: int, z0: float, z1: float) -> None:  # z[i0:i1] from z0 towards z1 (reached at i1)
        if i1 > i0:
            z[i0:i1] = z1 + (z0 - z1) * (1.0 - smooth(i1 - i0 + 1))[:-1]

    strokes = runs(pen)
    ups = runs(~pen)
    gap = {b: b - a for a, b in ups}  # pen-up run ending where a stroke begins: its length
    gap_after = {a: b - a for a, b in ups}
    for a, b in strokes:
        g = gap.get(a, k * 6)
        kf = min(k, max(1, g // 3))  # the final, slow approach from the hover height
        kd = min(k, max(1, g // 3))  # before it, down from the lift to the hover height
        ih = max(0, a - kf)
        i0 = max(0, ih - kd)
        z_h = min(hover, float(z[ih])) if ih > i0 else float(z[ih])
        ease(i0, ih, float(z[i0]), z_h)
        ease(ih, a, z_h, z_down)
        # lift-off is quick: a slow one would drag a tail of ink towards the next stroke
        kb = min(k_lift, max(1, gap_after.get(b, k_lift * 3) // 3))
        i1 = min(len(z) - 1, b - 1 + kb)
        if i1 > b - 1:
            z[b:i1 + 1] = z_down + (z[i1] - z_down) * smooth(i1 - b + 2)[1:]
        z[a:b] = z_down
    return z


def _pen_path_dmp(t: np.ndarray, xyz: np.ndarray, basis_s: float) -> DMP:
    """The DMP of a regenerated pen path, reproducing it to a few hundredths of a mm.

    Fitted on the path upsampled tenfold by a cubic spline, with one basis function per ``basis_s`` of the
    movement: with a fixed 100 functions fitted at the 100 Hz samples, the forcing term was free between
    samples and the fast strokes of a digit (500 mm/s) came out up to 4 mm off, the error carried on into
    every later stroke. The spline, not the model, fills in: the GP's mean between its training samples is
    not smoother than the samples themselves (at 1 kHz a short length scale shows as wiggles, and the
    fitted forcing term blew up on them)."""
    from scipy.interpolate import CubicSpline

    u = t - t[0]
    uf = np.linspace(0.0, float(u[-1]), 10 * (len(u) - 1) + 1)
    n_basis = int(np.clip(np.ceil(float(u[-1]) / basis_s), 20, 2000))
    from .models import DMP

    return DMP(n_basis=n_basis).fit(uf, CubicSpline(u, xyz, axis=0)(uf))


def _limit_acceleration(t: np.ndarray, Y: np.ndarray, pen: np.ndarray, tq: np.ndarray, a_max: float,
                        hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The path slowed, and only there, where it accelerates harder than ``a_max`` (mm/s^2): time stretched by
    sqrt(a / a_max) (acceleration goes with the inverse square of the time scale), spread over 40 ms either side
    so the speed changes smoothly; resampled on the plan's grid. The teacher's timing is kept everywhere else."""
    from scipy.interpolate import CubicSpline
    from scipy.ndimage import maximum_filter1d, uniform_filter1d

    acc = np.linalg.norm(np.diff(Y, 2, axis=0), axis=1) * hz * hz  # at samples 1 .. n-2
    f = np.sqrt(np.maximum(1.0, np.r_[acc[0], np.maximum(acc[:-1], acc[1:]), acc[-1]] / a_max))  # per segment
    w = max(1, int(round(0.04 * hz)))
    f = uniform_filter1d(maximum_filter1d(f, 2 * w + 1), 2 * w + 1)
    if f.max() <= 1.0 + 1e-9:
        return t, Y, pen, tq
    T = np.r_[0.0, np.cumsum(f / hz)]
    T *= np.ceil(T[-1] * hz - 1e-9) / (T[-1] * hz)  # a whole number of plan steps: the last sample is the end
    tn = np.arange(0.0, T[-1] + 1e-9, 1.0 / hz)
    idx = np.arange(len(Y), dtype=float)
    u = np.interp(tn, T, idx)  # where on the old grid each new sample falls
    return tn, CubicSpline(idx, Y, axis=0)(u), pen[np.round(u).astype(int)], np.interp(u, idx, tq)


def embed_full(Y_ink: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """Place the ink embedding at its samples' indices; pen-up samples get interpolated (never drawn)."""
    n = len(contact)
    Y = np.empty((n, 2))
    idx = np.flatnonzero(contact)
    for k in range(2):
        Y[:, k] = np.interp(np.arange(n), idx, Y_ink[:, k])
    return Y


class HandwritingSkill(Skill):
    """The base of the handwriting skills: what a skill that writes characters it learned from demonstrations shares.

    Learning (paper Sec. 3.2): :meth:`check_episode`, :meth:`learn_knowledge` (the knowledge model, eq. 1-4),
    :meth:`learn_motion` (the motion model, eq. 5, 7-26, and the pen path's DMP) and :meth:`model_arrays` (how
    they are stored). Generation (Sec. 3.3): :meth:`regenerate`, :meth:`reconstruct_page_path`,
    :meth:`pen_path_dmp`, and the planner: :meth:`plan` (the goal's characters, :meth:`expand`) or
    :meth:`plan_labels` (characters given) on the page's lines. Judgement: :meth:`split_ink`, :meth:`outcome`
    (with the subclass's :meth:`~isac_arch.skills.Skill.assess`). A subclass gives the skill's name, lexicon and
    models' schema, its :meth:`learn` (the reading of the knowledge model) and :meth:`assess`.
    """

    lexicon = {"action": dict(WRITE_ACTIONS)}
    observers = ("page",)  # the ink on the page (isac_handwriting.page:PageObserver)

    def __init__(self, config: dict[str, Any] | None = None, *, body: Any = None):
        super().__init__(config, body=body)
        c = self.config
        self.min_samples = int(c.get("min_samples", 20))
        # R = 100 (a 10 x 10 grid): with the paper's 25 the map smooths a 40 mm digit's corners by ~0.3 mm,
        # which cost a fifth of the teacher's path at 0.5 mm (measured in the writing bench, issue 13)
        self.motion_kwargs = {"n_basis": 100, **dict(c.get("motion", {}))}
        self._kin: Any = None
        self.plan_hz = float(c.get("plan_hz", 100.0))
        self.lift_mm = float(c.get("lift_mm", 10.0))
        self.press_mm = float(c.get("press_mm", 0.1))
        self.press_n = float(c.get("press_n", 2.5))
        # 50 ms, not 80: the final approach runs along the travel at the stroke's own entry speed, and a slow one
        # laid the pen down early, drawing a lead-in tick up to 10 mm long before a fast stroke's start (ink while
        # the plan's pen is up to 2.7 mm a digit, in 3-4 of 40 rehearsed digits; 0.04 s let one pen bounce)
        self.landing_s = float(c.get("landing_s", 0.05))
        self.hover_mm = float(c.get("hover_mm", 1.0))
        self.margin_s = float(c.get("margin_s", 0.15))
        #: an execution whose tracking error (RMS against its plan) is larger did not write what was planned
        self.max_tracking_rms_mm = float(c.get("max_tracking_rms_mm", 3.0))
        self.lift_min_mm = float(c.get("lift_min_mm", 1.5))
        self.lift_s = float(c.get("lift_s", 0.08))
        self.press_lead_s = float(c.get("press_lead_s", 0.02))
        self.friction_mu = float(c.get("friction_mu", 0.2))
        self.land_press = float(c.get("land_press", 2.0))
        self.land_press_s = float(c.get("land_press_s", 0.1))
        self.gap_mm = float(c.get("gap_mm", 5.0))
        self.word_gap_mm = float(c.get("word_gap_mm", 20.0))
        self.overrun_mm = float(c.get("overrun_mm", 20.0))
        self.travel_mm_s = float(c.get("travel_mm_s", 120.0))
        self.dmp_basis_s = float(c.get("dmp_basis_s", 0.0075))
        #: above this pen speed the press grows with the speed (up to ``land_press`` times): the fastest strokes
        #: (a 9's stem at 535 mm/s) lifted the pen off for 14 ms (issue 13); 0 turns it off
        self.press_fast_mm_s = float(c.get("press_fast_mm_s", 300.0) or 0.0)
        #: the plan is slowed, there only, where the teacher's path accelerates harder than this: a flick of 9 mm
        #: out and 4 mm back in 30 ms (45 m/s^2) at the end of a 5's bar asked the arm for 95 N m of feed-forward,
        #: and a bounce at a 9's end; 0 keeps the teacher's timing everywhere
        self.max_accel_m_s2 = float(c.get("max_accel_m_s2", 30.0) or 0.0)

    def _body(self) -> Any:
        """The body it writes with: the executive's, else (a skill made outside a group) the default body."""
        if self.body is None:
            from isac_arch.body import load_body

            self.body = load_body()
        return self.body

    # ------------------------------------------------------------------------------------ learning
    def check_episode(self, episode: Episode) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = episode.arrays
        if "theta" not in a:
            raise SkillError(f"episode {episode.id} has no theta array (N x (n_joints + 1): joint angles and time)")
        theta = np.asarray(a["theta"], float)
        n = self._body().n_joints
        if theta.ndim != 2 or theta.shape[1] != n + 1:
            raise SkillError(f"episode {episode.id}: theta must have shape (N, {n + 1}) (the body's {n} joints and "
                             f"time), got {theta.shape}")
        if len(theta) < self.min_samples:
            raise SkillError(f"episode {episode.id}: {len(theta)} samples, need at least {self.min_samples}")
        if not np.isfinite(theta).all():
            raise SkillError(f"episode {episode.id}: theta has {int((~np.isfinite(theta)).sum())} NaN/inf "
                             "values; the demonstration is kept, unlabelled")
        t = theta[:, n]
        if np.any(np.diff(t) <= 0):
            raise SkillError(f"episode {episode.id}: time stamps must increase")
        contact = np.asarray(a.get("contact", np.ones(len(theta), bool)), bool)
        if contact.shape != (len(theta),):
            raise SkillError(f"episode {episode.id}: contact must have shape ({len(theta)},), got {contact.shape}")
        if contact.sum() < 5:
            raise SkillError(f"episode {episode.id}: the pen touched the paper in {int(contact.sum())} samples: "
                             "no ink, nothing to recognise")
        return theta[:, :n], t, contact

    def learn_knowledge(self, q: np.ndarray, contact: np.ndarray, calibration: dict[str, np.ndarray]) -> KnowledgeModel:
        """The knowledge model of a demonstration (eq. 1-4): the original ISOMAP of its ink (``q`` of shape
        (N, n_joints), ``contact`` (N,)), oriented by the arm calibration's joint-space reference when it has one
        (MDS leaves the orientation arbitrary)."""
        from .models import KnowledgeModel

        cal = calibration
        return KnowledgeModel.learn(q, pen_down=contact, **({"reference": cal["reference"], "align": str(cal["align"])}
                                                            if "reference" in cal else {}))

    def learn_motion(self, t: np.ndarray, q: np.ndarray, contact: np.ndarray) -> tuple[MotionModel, DMP]:
        """The motion model (eq. 5, 7-26) of a demonstration (``t`` (N,), ``q`` (N, n_joints), ``contact`` (N,)), and
        the pattern generator of its pen path, fitted once here on the regenerated path (eq. 19-21, 28-29):
        fitting it when a command came was two thirds of the plan's time (35 ms of 50, issue 13)."""
        from .models import MotionModel

        mm = MotionModel.learn(t, q, **self.motion_kwargs)
        tg, _, world_mm, _ = self.regenerate(mm, t, contact)
        return mm, _pen_path_dmp(tg, world_mm, self.dmp_basis_s)

    @staticmethod
    def model_arrays(km: KnowledgeModel, mm: MotionModel, pen_dmp: DMP, t: np.ndarray,
                     contact: np.ndarray) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any], dict[str, np.ndarray]]:
        """The stored form of a behaviour model: the three models' params (knowledge, motion, pen DMP) and all their
        arrays (``km.``, ``mm.``, ``pd.`` prefixed, with the demonstration's ``t`` and ``contact``)."""
        kp, ka = km.to_state()
        mp, ma = mm.to_state()
        dp, da = pen_dmp.to_state()
        arrays = {**{_KM + k: v for k, v in ka.items()}, **{_MM + k: v for k, v in ma.items()},
                  **{_PD + k: v for k, v in da.items()}, "contact": contact, "t": t}
        return kp, mp, dp, arrays

    # ---------------------------------------------------------------------------------- generation
    def expand(self, goal: Goal) -> list[str]:
        """The characters a goal writes (one, by default: its object)."""
        return [goal.object]

    @staticmethod
    def motion_model(model: StoredModel) -> MotionModel:
        from .models import MotionModel

        params = model.meta["motion"]
        arrays = {k[len(_MM):]: v for k, v in model.arrays.items() if k.startswith(_MM)}
        return MotionModel.from_state(params, arrays)

    def regenerate(self, mm: MotionModel, t_demo: np.ndarray, contact: np.ndarray) -> tuple[
            np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The demonstration regenerated at ``plan_hz``: t (M,), theta (M, n_joints), pen tip (M, 3) world mm, pen_down."""
        from isac_arch.body import kinematics as kin

        t = np.arange(t_demo[0], t_demo[-1] + 1e-9, 1.0 / self.plan_hz)
        theta = mm.reconstruct(t)  # eq. (19)-(21), (28)
        if self._kin is None:  # the constant model, built once; one scratch data per skill instance
            pm = kin.build_model(self._body())
            self._kin = (pm, pm.createData())
        pm, pd = self._kin
        world = np.array([kin.tool_position(pm, pd, q) for q in theta]) * 1000.0  # eq. (29)
        pen = _clean_pen(np.interp(t, t_demo, np.asarray(contact, float)) > 0.5)
        return t, theta, world, pen

    def reconstruct_page_path(self, model: StoredModel, page: dict[str, Any]) -> tuple[np.ndarray, np.ndarray,
                                                                                       np.ndarray, np.ndarray]:
        """The demonstration regenerated: t (M,), theta (M, n_joints), pen path (M, 3) page mm, pen_down (M,)."""
        t, theta, world, pen = self.regenerate(self.motion_model(model), np.asarray(model.arrays["t"], float),
                                                np.asarray(model.arrays["contact"], bool))
        o, R = np.asarray(page["origin"]), np.asarray(page["rotation"])
        return t, theta, (world - 1000.0 * o) @ R, pen

    def pen_path_dmp(self, model: StoredModel, t: np.ndarray, xyz_page: np.ndarray,
                     page: dict[str, Any]) -> DMP:
        """The model's pen-path DMP, in world mm: the one stored when it was learned, or (a model stored before
        it was kept) fitted now on the regenerated path."""
        if model.meta.get("pen_dmp"):
            from .models import DMP

            return DMP.from_state(model.meta["pen_dmp"],
                                  {k[len(_PD):]: v for k, v in model.arrays.items() if k.startswith(_PD)})
        o, R = np.asarray(page["origin"]), np.asarray(page["rotation"])
        return _pen_path_dmp(t, 1000.0 * o + xyz_page @ R.T, self.dmp_basis_s)

    def plan(self, goal: Goal, models: list[StoredModel], context: dict[str, Any]) -> Plan:
        """The command on the page as a person writes it: after what is on the line being written, else at the
        start of the next line, else it is refused as not fitting (a new page is the person's to give)."""
        return self.plan_labels(goal, self.expand(goal), models, context)

    def plan_labels(self, goal: Goal, labels: list[str], models: list[StoredModel], context: dict[str, Any]) -> Plan:
        """:meth:`plan` for the characters ``labels`` (each with its model in ``models``), on the first line of
        the page where they fit after what is written there."""
        if len(models) != len(labels):
            raise SkillError(f"'{goal.words}' needs models for {labels}, got {len(models)}")
        page = context.get("observers", {}).get("page")
        if page is None:
            raise SkillError("the actuator has no page observer: is the writing skill installed in the group "
                             "(isac_handwriting.page:PageObserver)?")
        lines = page.get("lines_mm") or [page["band_mm"]]
        ink_x = page.get("lines_ink_x_max_mm") or [page.get("ink_x_max_mm")]
        used = [i for i, x in enumerate(ink_x) if x is not None]
        first = used[-1] if used else 0  # the line being written: the last one with ink
        tried = []
        for i in range(first, len(lines)):
            try:
                p = self._plan_on_line(goal, labels, models, context, page, lines[i], ink_x[i])
            except _DoesNotFit as exc:
                tried.append(f"line {i + 1}: {exc}")
                continue
            p.meta["line"] = i + 1
            return p
        raise SkillError(f"'{goal.words}' does not fit on the page ({'; '.join(tried)}); take a new page "
                         "(`isac page clear`)")

    def _plan_on_line(self, goal: Goal, labels: list[str], models: list[StoredModel], context: dict[str, Any],
                      page: dict[str, Any], band: list[float], x_free: float | None) -> Plan:
        o, R = np.asarray(page["origin"]), np.asarray(page["rotation"])
        speed = float(goal.modifiers.get("speed", 1.0))
        if not 0.1 <= speed <= 5.0:
            raise SkillError(f"speed factor {speed} is outside 0.1–5")
        size = goal.modifiers.get("size_mm")
        # the digits of one command are one word, a digit's gap apart; a new command starts a word's gap away
        same_word = int((context.get("command") or {}).get("index", 0)) > 0
        x_cursor = band[0] if x_free is None else float(x_free) + (self.gap_mm if same_word else self.word_gap_mm)
        pen_now = (np.asarray(context["tip"]) - o) @ R * 1000.0
        segs_t, segs_xyz, segs_q, segs_pen, digits = [], [], [], [], []  # noqa: E702
        t_now, p_now, v_now = 0.0, pen_now.copy(), None
        q_ref = np.asarray(context["q"], float)
        for lab, model in zip(labels, models):
            t, theta, xyz, pen = self.reconstruct_page_path(model, page)
            ink = xyz[pen]
            if len(ink) < 2:
                raise SkillError(f"the model of {lab!r} ({model.id}) has no ink")
            h = float(np.ptp(ink[:, 1]))
            scale = (float(size) / h) if size is not None else 1.0  # a size of 0 is refused below, not full size
            if not 0.2 <= scale <= 3.0:
                raise SkillError(f"size {size} mm is {scale:.1f}x the demonstration: stay within 0.2–3x")
            # place: left edge of the ink at the cursor, ink vertically centred in the writing band
            x0 = float(ink[:, 0].min())
            yc = 0.5 * (float(ink[:, 1].min()) + float(ink[:, 1].max()))
            target_left = x_cursor
            target_yc = 0.5 * (band[1] + band[3])
            # the DMP is the pattern generator: fitted on the regenerated pen path, it produces the same
            # movement at the new start (translation), scale (spatial scaling) and duration (temporal)
            # (in world mm, where it was fitted: a translation and a uniform scale on the page are the same in
            # the world, and the primitive is exact under both)
            dmp = self.pen_path_dmp(model, t, xyz, page)
            start = xyz[0].copy()
            start[0] = target_left + (xyz[0, 0] - x0) * scale
            start[1] = target_yc + (xyz[0, 1] - yc) * scale
            start[2] = xyz[0, 2]
            duration = float(t[-1] - t[0]) / speed
            tg, Yw = dmp.generate(start=1000.0 * o + R @ start, scale=scale, duration=duration, dt=1.0 / self.plan_hz)
            Y = (Yw - 1000.0 * o) @ R
            pen_g = np.interp(tg / duration * (t[-1] - t[0]), t - t[0], pen.astype(float)) > 0.5
            pen_g = _clean_pen(pen_g)
            # pen-up samples keep the demonstration's own lift, clear of the paper, and land softly; the ink
            # must touch: pen-down samples press (with the force below)
            Y[:, 2] = _soft_landing(Y[:, 2], pen_g, max(1, int(round(self.landing_s * self.plan_hz))),
                                    z_down=-self.press_mm, lift_min=self.lift_min_mm,
                                    k_lift=max(1, int(round(self.lift_s * self.plan_hz))), hover=self.hover_mm)
            # the demonstration's own approach and retreat (the teacher bringing the pen in from the home
            # pose) are not part of the digit: keep ``margin_s`` of them, the travel below does the rest
            ink_idx = np.flatnonzero(pen_g)
            m = int(round(self.margin_s * self.plan_hz))
            i0, i1 = max(0, ink_idx[0] - m), min(len(tg), ink_idx[-1] + m + 1)
            tg, Y, pen_g = tg[i0:i1] - tg[i0], Y[i0:i1], pen_g[i0:i1]
            tq = (tg + (i0 / self.plan_hz)) / duration * (t[-1] - t[0])  # demonstration time of each sample
            if self.max_accel_m_s2 > 0:
                tg, Y, pen_g, tq = _limit_acceleration(tg, Y, pen_g, tq, self.max_accel_m_s2 * 1000.0, self.plan_hz)
            # travel to the digit's start, pen lifted
            tr_t, tr_xyz = self._travel(p_now, Y[0], t_now, v0=v_now, v1=(Y[1] - Y[0]) * self.plan_hz)
            segs_t.append(tr_t); segs_xyz.append(tr_xyz); segs_pen.append(np.zeros(len(tr_t), bool))
            q_demo = np.array([np.interp(tq, t - t[0], theta[:, j])
                               for j in range(theta.shape[1])]).T
            # the joint reference (the tracker's null-space pull) goes over to the digit's own posture during the
            # travel: switched at the digit's start, it swung the arm's elbow and wrist in one control step,
            # with the tip held still, and that jolt (90 N at the wrist) stopped the arm (issue 13)
            u = np.linspace(0.0, 1.0, len(tr_t))[:, None]
            segs_q.append(q_ref + (q_demo[0] - q_ref) * (10 * u**3 - 15 * u**4 + 6 * u**5))
            t_now = tr_t[-1] + 1.0 / self.plan_hz if len(tr_t) else t_now
            segs_t.append(t_now + tg); segs_xyz.append(Y); segs_pen.append(pen_g)
            segs_q.append(q_demo)
            q_ref = q_demo[-1]
            t_now = t_now + tg[-1] + 1.0 / self.plan_hz
            p_now = Y[-1].copy()
            v_now = (Y[-1] - Y[-2]) * self.plan_hz
            ink_new = Y[pen_g]
            rec_meta = model.meta.get("recognised", {})
            digits.append({"label": lab, "model": model.id,
                           # what the robot itself read in the demonstration, and whether a person changed it
                           "demo_read": rec_meta.get("best"), "corrected": bool(model.meta.get("label_history")), "x_range_mm": [float(ink_new[:, 0].min()),
                                                                           float(ink_new[:, 0].max())],
                           "height_mm": float(np.ptp(ink_new[:, 1])),
                           # its planned pen-down strokes on the page (mm): what the rehearsal's ink is held to
                           "strokes_mm": [np.round(Y[a:b, :2], 2).tolist() for a, b in runs(pen_g)],
                           # its time in this plan, after any slow-down of a too hard acceleration
                           "duration_s": float(tg[-1]),
                           "demo_duration_s": float(t[-1] - t[0])})
            x_cursor = float(ink_new[:, 0].max()) + self.gap_mm
        # lift off at the end
        end = p_now.copy()
        end[2] = self.lift_mm
        tr_t, tr_xyz = self._travel(p_now, end, t_now, lift=False, v0=v_now)
        segs_t.append(tr_t); segs_xyz.append(tr_xyz); segs_pen.append(np.zeros(len(tr_t), bool))
        segs_q.append(np.repeat(q_ref[None], len(tr_t), 0))
        T = np.concatenate(segs_t)
        XYZ = np.concatenate(segs_xyz)
        # the writing band is where any 40 mm digit is known to be reachable; a little beyond it, up to the page's
        # margin, the rehearsal decides (joint limits, collisions)
        x_max = min(float(page["size_mm"][0]) - 10.0, band[2] + self.overrun_mm)
        if XYZ[:, 0].max() > x_max or XYZ[:, 0].min() < 0:
            raise _DoesNotFit(f"it would reach x = {XYZ[:, 0].max():.0f} mm")
        # a word that will not fit goes to the next line whole, as a person writes: the first goal of a command of
        # several is placed only where the rest would follow it on the line (each as wide as this one, a guess
        # the later goals' own plans make good), unless the line is empty and no other would take it either
        cmd = context.get("command") or {}
        n_rest = int(cmd.get("goals", 1)) - 1 - int(cmd.get("index", 0))
        if not same_word and n_rest > 0 and x_free is not None and digits:
            w = digits[-1]["x_range_mm"][1] - digits[0]["x_range_mm"][0]
            if XYZ[:, 0].max() + n_rest * (w / len(digits) + self.gap_mm) > x_max:
                raise _DoesNotFit(f"the word '{cmd.get('text', goal.words)}' would reach past x = {x_max:.0f} mm")
        tip = o + (XYZ / 1000.0) @ R.T
        pen_all = np.concatenate(segs_pen)
        # press on the paper while the pen is down, as the teacher did: a force into the page (its -z axis),
        # ramped over a few samples so the pen lands and leaves softly
        # the force starts a little before touch-down (``press_lead_s``) so the pen is already pressed when it
        # lands and does not bounce off the paper
        lead = max(0, int(round(self.press_lead_s * self.plan_hz)))
        ramp = np.zeros(len(pen_all))
        for a, b in runs(pen_all):
            i0 = max(0, a - lead)
            ramp[i0:a + 1] = np.linspace(0.0, self.land_press, a - i0 + 2)[1:]
            ramp[a:b] = 1.0  # and none once the pen is to lift: it leaves the paper at once
            # pressed harder as it lands: a teacher's stroke starts at speed (up to 800 mm/s at 40 mm), and the pen
            # landing that fast bounced off the paper within its first 50 ms (9 of 10 lifts inside strokes were
            # there; 2.0 x for 0.1 s left 5 of 11 in 46 rehearsed digits), then eased back to press_n
            k = min(b - a, int(round(self.land_press_s * self.plan_hz)))
            ramp[a:a + k] = self.land_press
            k2 = min(b - a - k, max(1, k // 2))
            ramp[a + k:a + k + k2] = np.linspace(self.land_press, 1.0, k2 + 1)[1:]
        if self.press_fast_mm_s > 0:  # pressed harder where the pen is fast (see __init__)
            sp = np.linalg.norm(np.gradient(XYZ[:, :2], T, axis=0), axis=1)
            extra = np.clip(sp / self.press_fast_mm_s - 1.0, 0.0, self.land_press - 1.0)
            ramp = np.where(pen_all, np.maximum(ramp, 1.0 + extra), ramp)
        force = -self.press_n * ramp[:, None] * R[:, 2][None, :]
        # and pushes the pen along its path against the paper's friction, as a writer does: the drag of mu times
        # the pressing force otherwise bent the compliant arm back and across each curve (with mu = 0.2, the
        # friction of the MJCF's pen on paper, the ink covered 99.8 % of the teacher's path at 0.5 mm instead of
        # 93.1 %, median of 20 digits, issue 13)
        if self.friction_mu > 0:
            v = np.gradient(XYZ[:, :2], T, axis=0)
            speed = np.linalg.norm(v, axis=1, keepdims=True)
            along = np.where(speed > 1.0, v / np.maximum(speed, 1e-9), 0.0)  # no push below 1 mm/s
            force = force + self.friction_mu * self.press_n * ramp[:, None] * (along @ R[:, :2].T)
        return Plan(t=T - T[0], q=np.concatenate(segs_q), tip=tip, tool_contact=pen_all, force=force,
                    meta={"digits": digits, "labels": labels})

    def _travel(self, p0: np.ndarray, p1: np.ndarray, t0: float, lift: bool = True,
                v0: np.ndarray | None = None, v1: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """A pen-up move from p0 to p1 (page mm): up to the lift height, across, down; quintic, leaving p0 at
        velocity ``v0`` and arriving at p1 at ``v1`` (mm/s; default at rest), with no acceleration at either
        end. The digit's own path begins and ends moving (the demonstration's approach and retreat, cut
        ``margin_s`` from the ink): a travel at rest there was a jump in velocity, whose spike of
        acceleration the tracker's feed-forward turned into a 90 N jolt at the wrist (issue 13)."""
        pts = [p0]
        if lift:
            pts += [np.r_[p0[:2], max(self.lift_mm, p0[2])], np.r_[p1[:2], max(self.lift_mm, p1[2])]]
        pts.append(p1)
        out_t, out_p = [], []
        t = t0
        legs = list(zip(pts[:-1], pts[1:]))
        for k, (a, b) in enumerate(legs):
            d = float(np.linalg.norm(b - a))
            T = max(0.12, d / self.travel_mm_s)
            n = max(2, int(np.ceil(T * self.plan_hz)))
            T = n / self.plan_hz
            s = np.linspace(0, 1, n, endpoint=False)[:, None]
            p = a + (b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5)
            if k == 0 and v0 is not None:  # quintic Hermite terms: velocity at one end, none at the other
                p = p + T * np.asarray(v0, float) * (s - 6 * s**3 + 8 * s**4 - 3 * s**5)
            if k == len(legs) - 1 and v1 is not None:
                p = p + T * np.asarray(v1, float) * (-4 * s**3 + 7 * s**4 - 3 * s**5)
            out_t.append(t + np.arange(n) / self.plan_hz)
            out_p.append(p)
            t += n / self.plan_hz
        return np.concatenate(out_t), np.concatenate(out_p)

    # ---------------------------------------------------------------------------------- assessment
    def split_ink(self, plan: Plan, strokes: list[np.ndarray]) -> list[list[np.ndarray]]:
        digits = plan.meta.get("digits", [])
        out: list[list[np.ndarray]] = [[] for _ in digits]
        for s in strokes:
            s = np.asarray(s, float)
            if not len(s):
                continue
            xc = float(s[:, 0].mean())
            k = int(np.argmin([abs(xc - 0.5 * sum(d["x_range_mm"])) for d in digits])) if digits else 0
            if out:
                out[k].append(s)
        return out

    def outcome(self, goal: Goal, plan: Plan, execution: Execution) -> Outcome:
        """An execution wrote what it was asked when it ended normally and left ink (every planned stroke is
        judged by what the page shows: the ink is read back as the rehearsal read it); its ink is kept with
        the episode, and a picture of the page is saved in the data directory."""
        strokes = observed_strokes(execution.observations)
        arrays = {f"ink_{i}": np.asarray(s, float) for i, s in enumerate(strokes)}
        data: dict[str, Any] = {"ink_strokes": len(strokes)}
        wanted = bool(np.asarray(plan.tool_contact).any())
        if strokes:
            verdict = self.assess(goal, plan, Rehearsal(t=np.zeros(0), q=np.zeros((0, plan.q.shape[1])), tip=np.zeros((0, 3)),
                                                        contact=np.zeros(0, bool), problems=[],
                                                        observations=execution.observations))
            data.update(assessment=verdict.data, recognised_ok=verdict.ok)
        actions = [ObserverAction("page", "save", {"name": f"pages/page-{time.strftime('%Y%m%d-%H%M%S')}.png"})] \
            if wanted else []
        if not execution.ok:
            return Outcome(False, execution.reason or "the execution did not end normally", data, arrays, actions)
        if "page" not in execution.observations:
            return Outcome(False, "the page could not be read after writing", data, arrays)
        if wanted and not strokes:
            return Outcome(False, "nothing was written: the pen left no ink", data, arrays, actions)
        # every planned stroke must be there, whole: judged on the actuator's clock, stroke by stroke
        page, report = execution.observations["page"], execution.report
        if wanted and page.get("starts") and report.get("t_sim_from") is not None:
            from .ink import stroke_lifts

            lf = stroke_lifts(page["starts"], [len(s) for s in strokes], float(page["rate_hz"]), plan.t,
                              plan.tool_contact, float(report["t_sim_from"]))
            data.update(strokes_planned=lf["planned"], strokes_missing=lf["missing"],
                        lifts_inside_strokes=lf["lifts_inside"])
            if lf["missing"]:
                return Outcome(False, f"{lf['missing']} of the {lf['planned']} planned strokes left no ink", data,
                               arrays, actions)
        rms = report.get("tracking_rms_mm")
        if rms is not None and rms > self.max_tracking_rms_mm:
            return Outcome(False, f"the arm tracked its plan {rms:.1f} mm off (RMS; at most "
                           f"{self.max_tracking_rms_mm:g} mm is writing)", data, arrays, actions)
        return Outcome(True, "", data, arrays, actions)


class _DoesNotFit(SkillError):
    """The command does not fit on the line it was planned on."""


def observed_strokes(observations: dict[str, Any]) -> list[np.ndarray]:
    """The ink strokes (page mm) the page observer saw."""
    return [np.asarray(s, float) for s in (observations.get("page") or {}).get("strokes", [])]
