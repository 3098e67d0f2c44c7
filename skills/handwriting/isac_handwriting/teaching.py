"""Teaching a digit: the writing skill's teacher path on the page, dragged through the generic teaching session.

:func:`teaching_path` turns a :class:`~isac_handwriting.strokes.TeacherPath` (page frame, mm, pen up and
down) into the world-frame :class:`~isac_arch.skills.TeachingPath` the arm's teaching session follows:
the pen path on the physics grid, and the pressing of each stroke, ramped in ``press_ramp_s`` starting
``press_lead_s`` before touch-down (so the pen is pressed when the stroke starts, as a tablet records its
first point only once the pen touches) and out ending ``press_tail_s`` after the stroke's last point.
:func:`teach` runs a whole demonstration and returns a :class:`CharacterRecording`, the episode with what the
teacher meant in page terms (for the benchmarks).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from isac_arch.skills import TeachingPath
from isac_arch.body.physics import BodyPhysics
from isac_arch.body.teaching import Recording, TeachParams, TeachingSession, UnreachablePathError
from isac_arch.body.teaching import check_reachable as _check_reachable_world

from isac_handwriting.strokes import TeacherPath, runs

__all__ = ["CharacterRecording", "UnreachablePathError", "check_reachable", "reach_centre_mm", "teach", "teaching_path"]

_ERR_OFF_PAPER = ("teacher path point {idx} (t = {t:.3f} s, page xyz = ({x:.1f}, {y:.1f}, {z:.1f}) mm) is "
                  "unreachable: it is off the paper (page is {W:.0f} x {H:.0f} mm, margin {mg} mm). Place the "
                  "digit inside the body's reach on its surface ({reach} mm) or make it smaller.")


def reach_centre_mm(spec: Any) -> tuple[float, float]:
    """The middle of the body's reach on its default surface, mm: where a demonstration is laid by default. It lies
    on a writing line (they fill the sheet), but a demonstration is drawn on the teaching sheet laid over the page
    (:class:`~isac_handwriting.page.PageObserver`): its ink never lands on the lines the writing uses."""
    x0, y0, x1, y1 = spec.surface().reach_mm
    return (x0 + x1) / 2.0, (y0 + y1) / 2.0


@dataclass
class CharacterRecording(Recording):
    """A :class:`~isac_arch.body.teaching.Recording` of a digit, with the teacher's intent on the page.

    ``teacher_xyz`` (N, 3) page mm and ``teacher_pen_down`` (N,) at the sample times: BENCHMARK ONLY.
    """

    teacher_xyz: NDArray[np.float64] | None = None
    teacher_pen_down: NDArray[np.bool_] | None = None
    label: str = ""
    digit_id: str = ""


def press_envelope(path: TeacherPath, t_grid: NDArray, ramp: float, lead: float = 0.0,
                   tail: float = 0.0) -> NDArray:
    """Pressing weight (K,) in [0, 1] on ``t_grid`` (s from the path's start)."""
    t_path = path.t - path.t[0]
    w = np.zeros(len(t_grid))
    for a, b in runs(path.pen_down):
        ta, tb = t_path[a], t_path[b - 1]
        if ramp <= 0:
            w[(t_grid >= ta) & (t_grid <= tb)] = 1.0
            continue
        up = (t_grid - (ta - lead)) / ramp
        down = (tb + tail - t_grid) / ramp
        w = np.maximum(w, np.clip(np.minimum(up, down), 0.0, 1.0))
    return w


def teaching_path(physics: BodyPhysics, path: TeacherPath, params: TeachParams | None = None) -> TeachingPath:
    """The world-frame path of the teacher's pen, on the physics grid (the pressing ramps are a few ms)."""
    from scipy.interpolate import PchipInterpolator

    prm = params or TeachParams()
    dt = physics.timestep
    t_path = path.t - path.t[0]
    tp = np.arange(int(np.floor(t_path[-1] / dt + 1e-9)) + 1) * dt
    # PCHIP, not a cubic spline: it keeps z exactly 0 along strokes (no ringing ahead of a lift)
    xyz = PchipInterpolator(t_path, path.xyz_page_mm, axis=0)(tp)
    press = press_envelope(path, tp, prm.press_ramp_s, prm.press_lead_s, prm.press_tail_s)
    return TeachingPath(t=tp, tip=physics.surface_to_world(xyz), press=press,
                        meta={"label": path.label, "sample": path.digit_id})


def _check_on_paper(physics: BodyPhysics, path: TeacherPath, prm: TeachParams) -> None:
    """Raise :class:`UnreachablePathError` (naming the point in page mm, ``xyz_page_mm``) for the first pen-down
    point off the paper by ``surface_margin_mm``."""
    surface = physics.spec.surface()
    W, H = surface.size_mm
    mg = prm.surface_margin_mm
    xyz = path.xyz_page_mm
    x, y = xyz[:, 0], xyz[:, 1]
    off = np.flatnonzero(path.pen_down & ~((mg <= x) & (x <= W - mg) & (mg <= y) & (y <= H - mg)))
    if off.size:
        i = int(off[0])
        px, py, pz = xyz[i]
        err = UnreachablePathError(_ERR_OFF_PAPER.format(idx=i, t=path.t[i], x=px, y=py, z=pz, W=W, H=H, mg=mg,
                                                         reach=list(surface.reach_mm)), i, xyz[i].copy())
        err.xyz_page_mm = xyz[i].copy()
        raise err


def check_reachable(physics: BodyPhysics, path: TeacherPath, params: TeachParams | None = None, *,
                    model: Any = None) -> TeachingPath:
    """Raise :class:`UnreachablePathError` unless the digit is on the paper and in reach; return its path.

    The error of a point off the paper names it in page mm (``xyz_page_mm``).
    """
    prm = params or TeachParams()
    _check_on_paper(physics, path, prm)
    tpath = teaching_path(physics, path, prm)
    _check_reachable_world(physics, tpath, prm, model=model)
    return tpath


def _ink_feed(ink: Any, physics: BodyPhysics) -> Callable[[BodyPhysics], None]:
    """``ink.update`` for every physics step, skipped where nothing touches anything after a step where nothing
    did (the recorder ended its stroke there and would record nothing more) when the ink samples every step (its
    default: the physics rate), so what it records is the same: it resynchronises on the next step fed to it."""
    d = physics.data
    if ink.rate_hz is not None and ink.rate_hz * physics.timestep < 1.0 - 1e-9:
        return ink.update  # an ink of its own rate: fed every step, so its samples keep their phase
    update = ink.update
    air = [False]  # the previous step fed had no contact at all

    def feed(ph: BodyPhysics) -> None:
        if d.ncon == 0:
            if air[0]:
                return
            air[0] = True
        else:
            air[0] = False
        update(ph)

    return feed


def teach(physics: BodyPhysics, path: TeacherPath, *, sample_hz: float = 100.0, params: TeachParams | None = None,
          ink: Any = None, model: Any = None, on_step: Callable[[BodyPhysics, bool], None] | None = None
          ) -> CharacterRecording:
    """Demonstrate the digit ``path`` by dragging the pen of the compliant arm, and record the encoders.

    ``ink`` (an :class:`~isac_handwriting.ink.InkRecorder`) is fed at every physics step of the recorded
    part (after the step, with the pen's pose and contact of the state it started from: see
    :meth:`~isac_arch.body.teaching.TeachingSession.advance`; an ink of the physics rate, the default, gets the
    session's ``track`` of the whole demonstration at once: the same strokes); ``on_step(physics, recording)`` after every
    physics step (the demonstration then runs a step at a time, the ink fed before each). Raises
    :class:`UnreachablePathError` before anything moves if a point is off the paper or out of reach (the reach is
    checked by the teaching session, in the same pass as its joint path).
    """
    prm = params or TeachParams()
    _check_on_paper(physics, path, prm)
    session = TeachingSession(physics, teaching_path(physics, path, prm), sample_hz=sample_hz, params=prm,
                              model=model)
    if on_step is None:
        dt = physics.timestep
        if ink is not None and (ink.rate_hz is None or abs(ink.rate_hz * dt - 1.0) < 1e-9):
            # an ink of every physics step: fed the tool's track of the whole demonstration at once (the hand's
            # grip runs it in one rollout)
            def track(t: NDArray, touching: NDArray, xyz: NDArray) -> None:
                ink.extend(t, touching, xyz, rate_hz=1.0 / dt)

            session.advance(len(session.world), track=track)
        else:
            session.advance(len(session.world), observe=None if ink is None else _ink_feed(ink, physics))
    while not session.done:
        recording = session.recording
        if recording and ink is not None:
            ink.update(physics)
        session.step()
        on_step(physics, recording)
    ep = session.finish()
    t_log = ep.t
    t_path = path.t - path.t[0]
    tx = np.c_[[np.interp(t_log, t_path, path.xyz_page_mm[:, j]) for j in range(3)]].T
    # the teacher's pen is down on the closed interval [first, last sample] of each stroke
    t_pd = np.zeros(len(t_log), dtype=bool)
    for a, b in runs(path.pen_down):
        t_pd |= (t_log >= t_path[a] - 1e-9) & (t_log <= t_path[b - 1] + 1e-9)
    return CharacterRecording(**{f: getattr(ep, f) for f in Recording.__dataclass_fields__}, teacher_xyz=tx,
                        teacher_pen_down=t_pd, label=path.label, digit_id=path.digit_id)
