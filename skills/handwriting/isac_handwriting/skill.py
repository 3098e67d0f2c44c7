"""The base of the handwriting skills: learning a behaviour model from a demonstration, regenerating it, planning
it on a line of the page, judging what was written. The digits (``isac_skill_writing``) and the letters
(``isac_skill_letters``) are skills on it; it registers no skill itself.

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
from typing import TYPE_CHECKING, Any, NamedTuple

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
        self._fitted_reference: tuple[np.ndarray] | None = None  # what orients its knowledge models, once found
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
        #: the space between the digits of one number: ``gap_h`` of the taller neighbour's height, at least
        #: ``gap_mm``. 5 mm between 40 mm digits crowded them (the demo page's "10" read as one glyph); a fifth of
        #: the height is the letters' spacing (0.3 x-height is 0.21 of a capital)
        self.gap_mm = float(c.get("gap_mm", 5.0))
        self.gap_h = float(c.get("gap_h", 0.2))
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

    def reference(self) -> np.ndarray:
        """The body's joint-space directions of its surface's axes: what orients a knowledge model.

        The one fitted on demonstrations taught through this very body, where the arm calibration
        (``data/arm_calibration.npz``) holds one and says it was made on it (its ``meta_body`` and joint count);
        else the one of its kinematics (:func:`~isac_handwriting.models.body_reference`, cached per body), which
        the fitted one matches to cosine 1.000 per axis but for a 3 % aspect (the data's own first-order
        correction). Measured on the body the shipped file was fitted on, the fitted one kept one more capital
        letter of 104 labelled (letters-labelling 0.933 -> 0.942) and one digit of 300 fewer (95.67 % against
        96.00 %): within a sample either way; the fitted one keeps the figures the recognisers were built with."""
        from .models import body_reference
        from .reading import load_calibration

        body = self._body()
        if self._fitted_reference is None:
            cal = load_calibration()
            ref = cal.get("reference")
            made_on = str(cal["meta_body"]) if "meta_body" in cal else None
            fits = ref is not None and made_on == body.name and np.shape(ref) == (body.n_joints, 2)
            self._fitted_reference = (np.asarray(ref, float) if fits else body_reference(body),)
        return self._fitted_reference[0]

    def learn_knowledge(self, q: np.ndarray, contact: np.ndarray, reference: np.ndarray) -> KnowledgeModel:
        """The knowledge model of a demonstration (eq. 1-4): the original ISOMAP of its ink (``q`` of shape
        (N, n_joints), ``contact`` (N,)); the body's joint-space directions of the surface's axes (``reference``,
        :meth:`reference`) fix the embedding's orientation (MDS leaves it arbitrary) from the joint samples alone."""
        from .models import KnowledgeModel

        return KnowledgeModel.learn(q, pen_down=contact, reference=reference, align="linear")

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
        start of the next line, else at the top of a new sheet (the full one saved before the arm moves)."""
        return self.plan_labels(goal, self.expand(goal), models, context)

    def plan_labels(self, goal: Goal, labels: list[str], models: list[StoredModel], context: dict[str, Any]) -> Plan:
        """:meth:`plan` for the characters ``labels`` (each with its model in ``models``), on the first line of
        the page where they fit after what is written there; on a full page, on the first line of a new sheet
        (``Plan.before`` asks the page observer for it, ``Plan.note`` says so). Refused only when they are wider
        than a whole line."""
        if len(models) != len(labels):
            raise SkillError(f"'{goal.words}' needs models for {labels}, got {len(models)}")
        page = context.get("observers", {}).get("page")
        if page is None:
            raise SkillError("the actuator has no page observer: is the writing skill installed in the group "
                             "(isac_handwriting.page:PageObserver)?")
        tried: list[str] = []
        p = self._plan_on_page(goal, labels, models, context, page, tried)
        if p is not None:
            return p
        from .page import fresh_sheet, new_sheet_action

        empty = all(x is None for x in (page.get("lines_ink_x_max_mm") or [page.get("ink_x_max_mm")]))
        if not empty:  # the page is full: the command goes to the top of a new sheet
            p = self._plan_on_page(goal, labels, models, context, fresh_sheet(page), tried)
            if p is not None:
                action, p.note = new_sheet_action(page)
                p.before = [action]
                p.meta["new_sheet"] = True
                return p
        line = (page.get("lines_mm") or [page["band_mm"]])[0]
        raise SkillError(f"'{goal.words}' is wider than a whole line of the page ({tried[-1].split(': ', 1)[-1]}; "
                         f"a line runs from x = {line[0]:.0f} to {line[2]:.0f} mm): ask for it smaller, or in parts")

    def _plan_on_page(self, goal: Goal, labels: list[str], models: list[StoredModel], context: dict[str, Any],
                      page: dict[str, Any], tried: list[str]) -> Plan | None:
        """The plan on the first line of the page's status ``page`` where the characters fit, from the line being
        written (the last one with ink) on; None when they fit on none (why, per line, appended to ``tried``)."""
        lines = page.get("lines_mm") or [page["band_mm"]]
        ink_x = page.get("lines_ink_x_max_mm") or [page.get("ink_x_max_mm")]
        used = [i for i, x in enumerate(ink_x) if x is not None]
        first = used[-1] if used else 0  # the line being written: the last one with ink
        for i in range(first, len(lines)):
            try:
                p = self._plan_on_line(goal, labels, models, context, page, lines[i], ink_x[i])
            except _DoesNotFit as exc:
                tried.append(f"line {i + 1}: {exc}")
                continue
            p.meta["line"] = i + 1
            return p
        return None

    def _plan_on_line(self, goal: Goal, labels: list[str], models: list[StoredModel], context: dict[str, Any],
                      page: dict[str, Any], band: list[float], x_free: float | None) -> Plan:
        """The command written on one line (``band``, page mm: x_min, y_min, x_max, y_max) after the line's ink
        (``x_free``, its rightmost x; None on an empty line): each digit laid out and its pen path made, the paths
        joined by pen-up travels, checked to fit the line, and the pen's force along it. Raises ``_DoesNotFit``
        when the command does not fit on this line."""
        o, R = np.asarray(page["origin"]), np.asarray(page["rotation"])
        speed = _speed_factor(goal)
        x_cursor, kind = self._line_start(band, x_free, context)
        paths, digits = [], []
        for lab, model in zip(labels, models):
            path = self._digit_path(lab, model, page, band, x_cursor, goal.modifiers.get("size_mm"), speed)
            h = float(np.ptp(path.xyz[path.pen][:, 1]))
            if digits:  # a digit's gap after the one before (placed at its ink's end), by the taller of the two
                path = _shifted(path, self._digit_gap(max(h, digits[-1]["height_mm"])))
            elif kind == "digit":  # the next digit of a number begun by an earlier goal of the command
                path = _shifted(path, self._digit_gap(h))
            paths.append(path)
            digits.append(_digit_meta(lab, model, paths[-1]))
            x_cursor = digits[-1]["x_range_mm"][1]
        T, XYZ, Q, pen, starts = self._assemble(paths, (np.asarray(context["tip"]) - o) @ R * 1000.0,
                                                np.asarray(context["q"], float))
        self._check_fits(XYZ, digits, goal, context, page, band, x_free)
        force = self._pen_force(T, XYZ, self._press_profile(T, XYZ, pen), R)
        latent = [{"name": lab, "t": (t0 - T[0] + p.t).tolist(), "z": p.z.tolist()}
                  for lab, p, t0 in zip(labels, paths, starts) if p.z is not None]
        return Plan(t=T - T[0], q=Q, tip=o + (XYZ / 1000.0) @ R.T, tool_contact=pen, force=force,
                    meta={"digits": digits, "labels": labels}, latent=latent)

    # ------------------------------------------------------------------- generation: the line's layout
    def _line_start(self, band: list[float], x_free: float | None, context: dict[str, Any]) -> tuple[float, str]:
        """Where (page mm, x) the command's first digit begins on the line, and what it follows: at the line's
        start when it is empty (``"line"``), else after its ink: a word's gap further for a new command
        (``"word"``), right after it for a later goal of the same command (``"digit"``: the digit's gap, which
        depends on its height, is added once it is made)."""
        if x_free is None:
            return band[0], "line"
        if _same_word(context):
            return float(x_free), "digit"
        return float(x_free) + self.word_gap_mm, "word"

    def _digit_gap(self, height_mm: float) -> float:
        """The space (mm) between two digits of one number, the taller of them ``height_mm`` tall."""
        return max(self.gap_mm, self.gap_h * height_mm)

    def _check_fits(self, XYZ: np.ndarray, digits: list[dict[str, Any]], goal: Goal, context: dict[str, Any],
                    page: dict[str, Any], band: list[float], x_free: float | None) -> None:
        """Raise ``_DoesNotFit`` when the assembled path (``XYZ``, array of shape (M, 3), page mm) leaves the
        line, or when the word it begins would not fit on the line after it.

        The line is in the body's reach (the lines fill the sheet it reaches); past its end, up to 10 mm from the
        sheet's edge, the rehearsal decides (joint limits, collisions). A word that will not fit goes to the next line
        whole, as a person writes: the first goal of a command of several is placed only where the rest would
        follow it on the line (each as wide as this one, a guess the later goals' own plans make good), unless
        the line is empty and no other would take it either."""
        x_max = min(float(page["size_mm"][0]) - 10.0, band[2] + self.overrun_mm)
        if XYZ[:, 0].max() > x_max or XYZ[:, 0].min() < 0:
            raise _DoesNotFit(f"it would reach x = {XYZ[:, 0].max():.0f} mm")
        cmd = context.get("command") or {}
        n_rest = int(cmd.get("goals", 1)) - 1 - int(cmd.get("index", 0))
        if not _same_word(context) and n_rest > 0 and x_free is not None and digits:
            w = digits[-1]["x_range_mm"][1] - digits[0]["x_range_mm"][0]
            if XYZ[:, 0].max() + n_rest * (w / len(digits) + self._digit_gap(digits[-1]["height_mm"])) > x_max:
                raise _DoesNotFit(f"the word '{cmd.get('text', goal.words)}' would reach past x = {x_max:.0f} mm")

    # ------------------------------------------------------------ generation: one digit's pen path
    def _digit_path(self, lab: str, model: StoredModel, page: dict[str, Any], band: list[float], x_cursor: float,
                    size: Any, speed: float) -> _DigitPath:
        """One digit's pen path, its left edge at ``x_cursor`` (page mm) and its ink centred on the line: the
        model's regenerated path placed by its DMP at the asked size and speed, landing softly, cut to the ink
        and its margins, slowed where it accelerates too hard; with the joint reference along it."""
        t, theta, xyz, pen = self.reconstruct_page_path(model, page)
        start, scale = _place_digit(lab, model, xyz, pen, band, x_cursor, size)
        duration = float(t[-1] - t[0]) / speed
        tg, Y, pen_g = self._generate(model, t, xyz, pen, page, start, scale, duration)
        # pen-up samples keep the demonstration's own lift, clear of the paper, and land softly; the ink must
        # touch: pen-down samples press (with the force of _press_profile)
        Y[:, 2] = self._pen_heights(Y[:, 2], pen_g)
        tg, Y, pen_g, tq = self._trim(tg, Y, pen_g, duration, t[-1] - t[0])
        if self.max_accel_m_s2 > 0:
            tg, Y, pen_g, tq = _limit_acceleration(tg, Y, pen_g, tq, self.max_accel_m_s2 * 1000.0, self.plan_hz)
        z = self.motion_model(model).latent(t)  # the GP's mean z(t), eq. (19)-(20), at the regenerated times
        return _DigitPath(t=tg, xyz=Y, pen=pen_g, q=_joint_reference(tq, t, theta),
                          demo_duration_s=float(t[-1] - t[0]), z=_joint_reference(tq, t, z))

    def _generate(self, model: StoredModel, t: np.ndarray, xyz: np.ndarray, pen: np.ndarray, page: dict[str, Any],
                  start: np.ndarray, scale: float, duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The model's pen path generated by its DMP at a new start, scale and duration (eq. 22-26).

        The DMP is the pattern generator: fitted on the regenerated pen path, it produces the same movement at
        the new start (translation), scale (spatial scaling) and duration (temporal), in world mm, where it was
        fitted: a translation and a uniform scale on the page are the same in the world, and the primitive is
        exact under both.

        Parameters
        ----------
        model : StoredModel
        t : array of shape (N,)
            The regenerated demonstration's time (s).
        xyz : array of shape (N, 3)
            Its pen path, page mm.
        pen : array of shape (N,)
            Its pen state (bool, True on the paper).
        page : dict
            The page observer's status (``origin``, ``rotation``).
        start : array of shape (3,)
            The path's first point, page mm.
        scale : float
            The spatial scale.
        duration : float
            The path's duration (s).

        Returns
        -------
        tg : array of shape (K,)
            Time from the path's start (s), at ``plan_hz``.
        Y : array of shape (K, 3)
            The pen path, page mm.
        pen_g : array of shape (K,)
            The demonstration's pen state at each sample, cleaned (bool).
        """
        o, R = np.asarray(page["origin"]), np.asarray(page["rotation"])
        dmp = self.pen_path_dmp(model, t, xyz, page)
        tg, Yw = dmp.generate(start=1000.0 * o + R @ start, scale=scale, duration=duration, dt=1.0 / self.plan_hz)
        Y = (Yw - 1000.0 * o) @ R
        pen_g = _clean_pen(np.interp(tg / duration * (t[-1] - t[0]), t - t[0], pen.astype(float)) > 0.5)
        return tg, Y, pen_g

    def _pen_heights(self, z: np.ndarray, pen: np.ndarray) -> np.ndarray:
        """The pen's height (page mm, array of shape (K,)) for the pen state ``pen`` (array of shape (K,)):
        pressed ``press_mm`` into the paper on it, lifted at least ``lift_min_mm`` off it, a soft landing at each
        stroke (see :func:`_soft_landing`)."""
        return _soft_landing(z, pen, max(1, int(round(self.landing_s * self.plan_hz))), z_down=-self.press_mm,
                             lift_min=self.lift_min_mm, k_lift=max(1, int(round(self.lift_s * self.plan_hz))),
                             hover=self.hover_mm)

    def _trim(self, tg: np.ndarray, Y: np.ndarray, pen: np.ndarray, duration: float,
              demo_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The path cut to its ink and ``margin_s`` either side: the demonstration's own approach and retreat (the
        teacher bringing the pen in from the home pose) are not part of the digit, the travels do the rest.

        Parameters
        ----------
        tg : array of shape (K,)
            Time (s) from the path's start, at ``plan_hz``.
        Y : array of shape (K, 3)
            The pen path, page mm.
        pen : array of shape (K,)
            The pen state (bool).
        duration : float
            The generated path's duration (s).
        demo_s : float
            The demonstration's duration (s).

        Returns
        -------
        tg, Y, pen : arrays of shapes (L,), (L, 3), (L,)
            The cut path, its time from its own first sample.
        tq : array of shape (L,)
            The demonstration's time of each sample (s from its start).
        """
        ink_idx = np.flatnonzero(pen)
        m = int(round(self.margin_s * self.plan_hz))
        i0, i1 = max(0, ink_idx[0] - m), min(len(tg), ink_idx[-1] + m + 1)
        tg, Y, pen = tg[i0:i1] - tg[i0], Y[i0:i1], pen[i0:i1]
        return tg, Y, pen, (tg + (i0 / self.plan_hz)) / duration * demo_s

    # ------------------------------------------------------------- generation: the line's trajectory
    def _assemble(self, paths: list[_DigitPath], p0: np.ndarray,
                  q0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[float]]:
        """The digits' paths joined into one trajectory: a pen-up travel from ``p0`` to each digit's start, the
        digit, and a lift off at the end; the joint reference (the tracker's null-space pull) goes over from
        ``q0`` to each digit's own posture during the travel to it.

        Parameters
        ----------
        paths : list of _DigitPath
            The digits, in writing order.
        p0 : array of shape (3,)
            The pen's position now, page mm.
        q0 : array of shape (n_joints,)
            The joint angles now (rad).

        Returns
        -------
        T : array of shape (M,)
            Time (s), the first sample at 0, at ``plan_hz``.
        XYZ : array of shape (M, 3)
            The pen path, page mm.
        Q : array of shape (M, n_joints)
            The joint reference (rad).
        pen : array of shape (M,)
            Where the pen should be on the paper (bool).
        starts : list of float
            Each digit's start on ``T``'s clock (its latent track's).
        """
        hz = self.plan_hz
        starts: list[float] = []
        segs_t, segs_xyz, segs_q, segs_pen = [], [], [], []  # noqa: E702
        t_now, p_now, v_now, q_ref = 0.0, p0.copy(), None, q0
        for d in paths:
            tr_t, tr_xyz = self._travel(p_now, d.xyz[0], t_now, v0=v_now, v1=(d.xyz[1] - d.xyz[0]) * hz)
            segs_t.append(tr_t); segs_xyz.append(tr_xyz); segs_pen.append(np.zeros(len(tr_t), bool))
            # switched at the digit's start, the joint reference swung the arm's elbow and wrist in one control
            # step, with the tip held still, and that jolt (90 N at the wrist) stopped the arm (issue 13)
            segs_q.append(_blend_reference(q_ref, d.q[0], len(tr_t)))
            t_now = tr_t[-1] + 1.0 / hz if len(tr_t) else t_now
            starts.append(t_now)
            segs_t.append(t_now + d.t); segs_xyz.append(d.xyz); segs_pen.append(d.pen)
            segs_q.append(d.q)
            q_ref = d.q[-1]
            t_now = t_now + d.t[-1] + 1.0 / hz
            p_now = d.xyz[-1].copy()
            v_now = (d.xyz[-1] - d.xyz[-2]) * hz
        end = p_now.copy()  # lift off at the end
        end[2] = self.lift_mm
        tr_t, tr_xyz = self._travel(p_now, end, t_now, lift=False, v0=v_now)
        segs_t.append(tr_t); segs_xyz.append(tr_xyz); segs_pen.append(np.zeros(len(tr_t), bool))
        segs_q.append(np.repeat(q_ref[None], len(tr_t), 0))
        return (np.concatenate(segs_t), np.concatenate(segs_xyz), np.concatenate(segs_q), np.concatenate(segs_pen),
                starts)

    # ----------------------------------------------------------------- generation: the pen's force
    def _press_profile(self, T: np.ndarray, XYZ: np.ndarray, pen: np.ndarray) -> np.ndarray:
        """How hard the pen presses along the plan, in multiples of ``press_n`` (array of shape (M,)), for its
        time ``T`` (M,), path ``XYZ`` (M, 3) page mm and pen state ``pen`` (M,).

        It presses while the pen is down, as the teacher did, ramped up over ``press_lead_s`` before touch-down
        so the pen is already pressed when it lands and does not bounce off the paper, and none once the pen is
        to lift: it leaves the paper at once. It presses ``land_press`` times harder as it lands: a teacher's
        stroke starts at speed (up to 800 mm/s at 40 mm), and the pen landing that fast bounced off the paper
        within its first 50 ms (9 of 10 lifts inside strokes were there; 2.0 x for 0.1 s left 5 of 11 in 46
        rehearsed digits), then eases back; and harder where the pen is fast (``press_fast_mm_s``)."""
        lead = max(0, int(round(self.press_lead_s * self.plan_hz)))
        ramp = np.zeros(len(pen))
        for a, b in runs(pen):
            i0 = max(0, a - lead)
            ramp[i0:a + 1] = np.linspace(0.0, self.land_press, a - i0 + 2)[1:]
            ramp[a:b] = 1.0
            k = min(b - a, int(round(self.land_press_s * self.plan_hz)))
            ramp[a:a + k] = self.land_press
            k2 = min(b - a - k, max(1, k // 2))
            ramp[a + k:a + k + k2] = np.linspace(self.land_press, 1.0, k2 + 1)[1:]
        if self.press_fast_mm_s > 0:
            sp = np.linalg.norm(np.gradient(XYZ[:, :2], T, axis=0), axis=1)
            extra = np.clip(sp / self.press_fast_mm_s - 1.0, 0.0, self.land_press - 1.0)
            ramp = np.where(pen, np.maximum(ramp, 1.0 + extra), ramp)
        return ramp

    def _pen_force(self, T: np.ndarray, XYZ: np.ndarray, ramp: np.ndarray, R: np.ndarray) -> np.ndarray:
        """The force the pen exerts (N, world frame; array of shape (M, 3)): ``ramp`` (M,) times ``press_n`` into
        the page (its -z axis; ``R`` (3, 3), the page's rotation), and a push along its path (``XYZ`` (M, 3) page
        mm at times ``T`` (M,)) against the paper's friction, as a writer does: the drag of mu times the pressing
        force otherwise bent the compliant arm back and across each curve (with mu = 0.2, the friction of the
        MJCF's pen on paper, the ink covered 99.8 % of the teacher's path at 0.5 mm instead of 93.1 %, median of
        20 digits, issue 13)."""
        force = -self.press_n * ramp[:, None] * R[:, 2][None, :]
        if self.friction_mu > 0:
            v = np.gradient(XYZ[:, :2], T, axis=0)
            speed = np.linalg.norm(v, axis=1, keepdims=True)
            along = np.where(speed > 1.0, v / np.maximum(speed, 1e-9), 0.0)  # no push below 1 mm/s
            force = force + self.friction_mu * self.press_n * ramp[:, None] * (along @ R[:, :2].T)
        return force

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


class _DigitPath(NamedTuple):
    """One digit's planned pen path, before the travels join it to the others."""

    t: np.ndarray  #: (K,) s from its first sample, at the plan's rate
    xyz: np.ndarray  #: (K, 3) pen path, page mm
    pen: np.ndarray  #: (K,) bool, the pen on the paper
    q: np.ndarray  #: (K, n_joints) the joint reference (rad): the demonstration's posture at each sample
    demo_duration_s: float  #: the demonstration's duration
    z: np.ndarray | None = None  #: (K, d) the motion model's latent trajectory at each sample


def _same_word(context: dict[str, Any]) -> bool:
    """Whether the goal continues its command's word: a later goal of the same command."""
    return int((context.get("command") or {}).get("index", 0)) > 0


def _speed_factor(goal: Goal) -> float:
    """The goal's speed factor (``speed`` modifier, default 1), refused outside 0.1-5."""
    speed = float(goal.modifiers.get("speed", 1.0))
    if not 0.1 <= speed <= 5.0:
        raise SkillError(f"speed factor {speed} is outside 0.1–5")
    return speed


def _place_digit(lab: str, model: StoredModel, xyz: np.ndarray, pen: np.ndarray, band: list[float],
                 x_cursor: float, size: Any) -> tuple[np.ndarray, float]:
    """Where a digit's path starts and its scale: its ink's left edge at ``x_cursor``, the ink centred vertically
    in the line, ``size`` mm tall (None: the demonstration's size).

    Parameters
    ----------
    lab : str
        The digit, for the error.
    model : StoredModel
        Its model, for the error.
    xyz : array of shape (N, 3)
        The regenerated demonstration's pen path, page mm.
    pen : array of shape (N,)
        Its pen state (bool).
    band : list of 4 float
        The line, page mm (x_min, y_min, x_max, y_max).
    x_cursor : float
        Where the ink begins, page mm.
    size : float or None
        The ink's height (mm).

    Returns
    -------
    start : array of shape (3,)
        The placed path's first point, page mm.
    scale : float
        The spatial scale, within 0.2-3 (else SkillError).
    """
    ink = xyz[pen]
    if len(ink) < 2:
        raise SkillError(f"the model of {lab!r} ({model.id}) has no ink")
    h = float(np.ptp(ink[:, 1]))
    scale = (float(size) / h) if size is not None else 1.0  # a size of 0 is refused below, not full size
    if not 0.2 <= scale <= 3.0:
        raise SkillError(f"size {size} mm is {scale:.1f}x the demonstration: stay within 0.2–3x")
    x0 = float(ink[:, 0].min())
    yc = 0.5 * (float(ink[:, 1].min()) + float(ink[:, 1].max()))
    target_yc = 0.5 * (band[1] + band[3])
    start = xyz[0].copy()
    start[0] = x_cursor + (xyz[0, 0] - x0) * scale
    start[1] = target_yc + (xyz[0, 1] - yc) * scale
    start[2] = xyz[0, 2]
    return start, scale


def _shifted(path: _DigitPath, dx_mm: float) -> _DigitPath:
    """The digit's path moved ``dx_mm`` along the line (page x): the pen-path DMP is exact under a translation."""
    return path._replace(xyz=path.xyz + np.array([dx_mm, 0.0, 0.0]))


def _joint_reference(tq: np.ndarray, t: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """The demonstration's joint angles ``theta`` (N, n_joints) at times ``t`` (N,), at its times ``tq`` (K,)
    from its start: array of shape (K, n_joints)."""
    return np.array([np.interp(tq, t - t[0], theta[:, j]) for j in range(theta.shape[1])]).T


def _blend_reference(q0: np.ndarray, q1: np.ndarray, n: int) -> np.ndarray:
    """A minimum-jerk blend from ``q0`` to ``q1`` (arrays of shape (n_joints,)) over ``n`` samples: array of shape
    (n, n_joints), ``q0`` first and ``q1`` last."""
    u = np.linspace(0.0, 1.0, n)[:, None]
    return q0 + (q1 - q0) * (10 * u**3 - 15 * u**4 + 6 * u**5)


def _digit_meta(lab: str, model: StoredModel, path: _DigitPath) -> dict[str, Any]:
    """What the plan keeps of a digit for its assessment: its model, its ink's extent and strokes (page mm)."""
    ink = path.xyz[path.pen]
    rec_meta = model.meta.get("recognised", {})
    return {"label": lab, "model": model.id,
            # what the robot itself read in the demonstration, and whether a person changed it
            "demo_read": rec_meta.get("best"), "corrected": bool(model.meta.get("label_history")),
            "x_range_mm": [float(ink[:, 0].min()), float(ink[:, 0].max())],
            "height_mm": float(np.ptp(ink[:, 1])),
            # its planned pen-down strokes on the page (mm): what the rehearsal's ink is held to
            "strokes_mm": [np.round(path.xyz[a:b, :2], 2).tolist() for a, b in runs(path.pen)],
            # its time in this plan, after any slow-down of a too hard acceleration
            "duration_s": float(path.t[-1]),
            "demo_duration_s": path.demo_duration_s}


def observed_strokes(observations: dict[str, Any]) -> list[np.ndarray]:
    """The ink strokes (page mm) the page observer saw."""
    return [np.asarray(s, float) for s in (observations.get("page") or {}).get("strokes", [])]
