"""Kinesthetic teaching: a simulated teacher DRAGS the pen along a path while the arm is compliant.

A task in dm_control's sense: :func:`teach` keeps only its parameters and receives the
physics. The arm is put in teach mode (gravity compensated, servos off) and the only thing
that moves it is the teacher's wrench at the pen tip
(:meth:`~isac_sim.physics.ArmPhysics.apply_pen_tip_wrench`), written each physics step:

    W = W_ff(t) + K (x_des - x) + D (v_des - v)              (6-D: force at the tip, torque)

* the feedback part is a Cartesian impedance (the teacher's grip): position of the tip and
  the pen's orientation, held at the orientation the pen has when teaching starts (the
  teacher holds the pen, so the arm's redundancy does not drift);
* ``W_ff`` is the teacher's internal model of the load (humans move familiar loads with a
  learnt feed-forward): the wrench at the tip that would carry the arm along the path,
  ``J^-T tau_ff``, with tau_ff from MuJoCo's inverse dynamics (``mj_inverse``, contacts
  off) along the joint path that realises the pose path. The arm is never set to that joint
  path: it only shapes the force; what the encoders record is what the physics did.
* the grip is stiffer along the paper's normal (``normal_stiffness``) than along it, and
  during pen-down the teacher adds a downward force ``normal_stiffness * press_depth_mm``
  (ramped in just before touch-down and out just after the stroke's last point); the pen
  then slides on the paper with friction (mu = 0.2) at about 2.5 N.

The joint encoders are sampled at ``sample_hz``; :class:`Episode` holds what a robot would
log (t, q, contact, force) and, for benchmarks only, what the teacher meant.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import mujoco
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from . import kinematics as kin
from .digits import TeacherPath
from .physics import PAGE_SIZE_MM, ArmPhysics

__all__ = ["TeachParams", "Episode", "UnreachablePathError", "check_reachable", "teach"]

_ERR_UNREACHABLE = (
    "teacher path point {idx} (t = {t:.3f} s, page xyz = ({x:.1f}, {y:.1f}, {z:.1f}) mm) is unreachable: {why}. "
    "Place the digit inside the writing band isac_sim.physics.WRITING_BAND_MM or make it smaller."
)
_ERR_RATE = (
    "sample_hz ({got}) must divide the physics rate ({rate:.1f} Hz) into a whole number of steps; "
    "use e.g. 100, 125, 250 or 500 Hz."
)


class UnreachablePathError(ValueError):
    """A point of the teacher's path cannot be reached with the pen held as it is."""

    def __init__(self, message: str, index: int, xyz_page_mm: NDArray[np.float64]) -> None:
        super().__init__(message)
        #: index of the offending sample in the path
        self.index = index
        #: the offending point, page frame, mm
        self.xyz_page_mm = xyz_page_mm


@dataclass(frozen=True)
class TeachParams:
    """The teacher's grip and pressing, tuned on held-out writers (see ``isac_sim.bench``).

    Attributes
    ----------
    stiffness : float
        Translational grip stiffness K, N/m.
    damping : float
        Translational damping D, N s/m.
    normal_stiffness, normal_damping : float
        Grip stiffness and damping along the paper's normal, N/m and N s/m: the teacher
        holds the pen height firmly so the inertial forces of fast strokes do not make the
        pen hop off the paper.
    rot_stiffness, rot_damping : float
        Rotational grip, N m/rad and N m s/rad (keeps the pen's orientation).
    press_depth_mm : float
        Pressing while writing, as a depth below the paper: the teacher adds a downward
        force ``normal_stiffness * depth`` on pen-down (ramped over ``press_ramp_s`` after touch-down
        and before lift-off, so the pen lands and leaves exactly when the path says).
    press_ramp_s : float
        Ramp of the pressing force, s.
    press_lead_s, press_tail_s : float
        The pressing starts ramping this long before touch-down, and ends this long after
        the stroke's last point, s.
    feedforward : bool
        Use the teacher's internal model (inverse-dynamics feed-forward).
    premove_speed_mm_s : float
        Speed of the unrecorded move bringing the pen to the path's start.
    joint_margin : float
        Reachability: every joint must stay this far (rad) inside its limits.
    page_margin_mm : float
        Reachability: pen-down points must lie this far inside the page edges.
    check_every : int
        Reachability: IK on every n-th path sample (plus every stroke's ends).
    """

    stiffness: float = 4000.0
    damping: float = 60.0
    normal_stiffness: float = 20000.0
    normal_damping: float = 150.0
    rot_stiffness: float = 30.0
    rot_damping: float = 0.5
    press_depth_mm: float = 0.1
    press_ramp_s: float = 0.004
    press_lead_s: float = 0.004
    press_tail_s: float = 0.002
    feedforward: bool = True
    premove_speed_mm_s: float = 100.0
    joint_margin: float = 0.05
    page_margin_mm: float = 2.0
    check_every: int = 10


@dataclass
class Episode:
    """One demonstration, sampled at ``sample_hz``.

    Attributes
    ----------
    t : ndarray of shape (N,)
        Time from the start of the path, s.
    q : ndarray of shape (N, 6)
        Joint encoders, rad.
    contact : ndarray of shape (N,), bool
        Pen touching the paper.
    force : ndarray of shape (N,)
        Pen/paper normal force, N.
    teacher_xyz : ndarray of shape (N, 3)
        BENCHMARK ONLY, never for learning: the teacher's intended pen position, page mm.
    teacher_pen_down : ndarray of shape (N,), bool
        BENCHMARK ONLY: the teacher's intended pen state.
    sample_hz : float
    label, digit_id : str
        What was taught (the teacher knows; learning must not use it).
    wall_time_s, sim_time_s : float
        Cost of teaching (including the unrecorded pre-move).
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    contact: NDArray[np.bool_]
    force: NDArray[np.float64]
    teacher_xyz: NDArray[np.float64]
    teacher_pen_down: NDArray[np.bool_]
    sample_hz: float
    label: str = ""
    digit_id: str = ""
    wall_time_s: float = 0.0
    sim_time_s: float = 0.0
    extra: dict = field(default_factory=dict)

    def theta(self) -> NDArray[np.float64]:
        """The paper's theta_s: joint angles and time, array of shape (N, 7)."""
        return np.c_[self.q, self.t]


def _vee_skew(M: NDArray[np.float64]) -> NDArray[np.float64]:
    # rotation vector of a near-identity rotation (first-order log3)
    return 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])


def _world_path(physics: ArmPhysics, path: TeacherPath, dt: float, premove_speed: float):
    """Resample the target on the physics grid, with the unrecorded pre-move in front.

    Returns t_grid (K,) relative to the path's start (negative during the pre-move), the
    world targets (K, 3) m, and the index of the first recorded step.
    """
    from scipy.interpolate import PchipInterpolator

    p_start = physics.pen_tip()
    p0 = physics.page_to_world(path.xyz_page_mm[0])
    dist = float(np.linalg.norm(p0 - p_start) * 1000.0)
    T_pre = max(0.3, dist / premove_speed + 0.2)
    n_pre = int(np.ceil(T_pre / dt))
    T_pre = n_pre * dt
    s = np.arange(n_pre) / n_pre
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum jerk
    pre = p_start + mj[:, None] * (p0 - p_start)
    n_path = int(np.floor(path.duration / dt + 1e-9)) + 1
    tp = np.arange(n_path) * dt
    # PCHIP, not a cubic spline: it keeps z exactly 0 along strokes (no ringing ahead of a lift)
    xyz = PchipInterpolator(path.t - path.t[0], path.xyz_page_mm, axis=0)(tp)
    world = np.r_[pre, physics.page_to_world(xyz)]
    t_grid = np.r_[-T_pre + np.arange(n_pre) * dt, tp]
    return t_grid, world, n_pre


def check_reachable(
    physics: ArmPhysics,
    path: TeacherPath,
    params: TeachParams | None = None,
    *,
    model: pin.Model | None = None,
) -> None:
    """Raise :class:`UnreachablePathError` unless the whole path is reachable.

    Checks, before anything moves: pen-down points on the paper (with margin); IK of the
    pen pose (current pen orientation) on every ``check_every``-th sample and every stroke's
    ends converges, within the joint limits by ``joint_margin``.
    """
    prm = params or TeachParams()
    m = model if model is not None else kin.build_model()
    d = m.createData()
    lo, hi = m.lowerPositionLimit + prm.joint_margin, m.upperPositionLimit - prm.joint_margin
    R0 = physics.pen_tip_rotation()
    xyz = path.xyz_page_mm
    W, H = PAGE_SIZE_MM
    mg = prm.page_margin_mm
    for i in np.flatnonzero(path.pen_down):
        x, y, z = xyz[i]
        if not (mg <= x <= W - mg and mg <= y <= H - mg):
            raise UnreachablePathError(
                _ERR_UNREACHABLE.format(idx=i, t=path.t[i], x=x, y=y, z=z,
                                        why=f"it is off the paper (page is {W:.0f} x {H:.0f} mm, margin {mg} mm)"),
                int(i), xyz[i].copy())
    idx = set(range(0, len(xyz), max(1, prm.check_every))) | {len(xyz) - 1}
    edges = np.flatnonzero(np.diff(path.pen_down.astype(int)) != 0)
    idx |= set(edges.tolist()) | set((edges + 1).tolist())
    q = physics.qpos
    world = physics.page_to_world(xyz)
    for i in sorted(idx):
        x, y, z = xyz[i]
        try:
            q = kin.inverse_kinematics(m, d, pin.SE3(R0, world[i]), q, tol=1e-8, max_iter=100)
        except kin.InverseKinematicsError as exc:
            raise UnreachablePathError(
                _ERR_UNREACHABLE.format(idx=i, t=path.t[i], x=x, y=y, z=z,
                                        why=f"no joint angles put the pen there ({exc.residual * 1000:.1f} mm / rad left)"),
                int(i), xyz[i].copy()) from exc
        bad = np.flatnonzero((q < lo) | (q > hi))
        if bad.size:
            j = int(bad[0])
            raise UnreachablePathError(
                _ERR_UNREACHABLE.format(idx=i, t=path.t[i], x=x, y=y, z=z,
                                        why=f"joint {physics.model.joint(j).name} would be at {q[j]:.3f} rad, within "
                                            f"{prm.joint_margin} rad of its limits [{m.lowerPositionLimit[j]:.2f}, {m.upperPositionLimit[j]:.2f}]"),
                int(i), xyz[i].copy())


def _press_envelope(path: TeacherPath, t_grid: NDArray, ramp: float, lead: float = 0.0, tail: float = 0.0) -> NDArray:
    """Pressing weight (K,) in [0, 1] on the physics grid.

    1 inside strokes; ramps up over ``ramp`` s starting ``lead`` s before touch-down (so the
    pen is already pressed when the stroke starts, as a tablet records its first point only
    once the pen touches) and down over ``ramp`` s ending ``tail`` s after the last point
    (a tablet's last point comes just before the pen leaves).
    """
    t_path = path.t - path.t[0]
    w = np.zeros(len(t_grid))
    for a, b in zip(*_runs(path.pen_down)):
        ta, tb = t_path[a], t_path[b - 1]
        if ramp <= 0:
            w[(t_grid >= ta) & (t_grid <= tb)] = 1.0
            continue
        up = (t_grid - (ta - lead)) / ramp
        down = (tb + tail - t_grid) / ramp
        w = np.maximum(w, np.clip(np.minimum(up, down), 0.0, 1.0))
    return w


def _runs(mask: NDArray) -> tuple[NDArray, NDArray]:
    """Starts and (exclusive) ends of the runs of True in a boolean array."""
    m = np.r_[False, mask, False].astype(int)
    dm = np.diff(m)
    return np.flatnonzero(dm == 1), np.flatnonzero(dm == -1)


def _feedforward(physics: ArmPhysics, model: pin.Model, world: NDArray, R0: NDArray, dt: float, stride: int = 3) -> NDArray:
    """Teacher's internal model: the tip wrench (K, 6) carrying the arm along the pose path."""
    from scipy.interpolate import CubicSpline

    data = model.createData()
    K = len(world)
    # IK on every `stride`-th grid point (warm-started: 1-3 Newton steps each), then a cubic
    # spline gives q, qd, qdd on the whole grid: the internal model needs no more accuracy
    knots = np.unique(np.r_[np.arange(0, K, stride), K - 1])
    qk = np.empty((len(knots), 6))
    q = physics.qpos
    for i, k in enumerate(knots):
        q = kin.inverse_kinematics(model, data, pin.SE3(R0, world[k]), q, tol=1e-8, max_iter=50)
        qk[i] = q
    spl = CubicSpline(knots * dt, qk, axis=0)
    tg = np.arange(K) * dt
    qs, qd, qdd = spl(tg), spl(tg, 1), spl(tg, 2)
    mm = physics.model
    md = mujoco.MjData(mm)
    saved = mm.opt.disableflags
    mm.opt.disableflags = saved | mujoco.mjtDisableBit.mjDSBL_CONTACT
    J = np.empty((K, 6, 6))
    tau = np.empty((K, 6))
    jac = np.zeros((6, 6))
    sid = mm.site("pen_tip").id
    try:
        for k in range(K):
            md.qpos[:] = qs[k]
            md.qvel[:] = qd[k]
            md.qacc[:] = qdd[k]
            mujoco.mj_inverse(mm, md)
            mujoco.mj_jacSite(mm, md, jac[:3], jac[3:], sid)
            J[k] = jac
            # qfrc_inverse already has the passive forces (damping, gravcomp) taken off
            tau[k] = md.qfrc_inverse
    finally:
        mm.opt.disableflags = saved
    # the wrench at the tip producing tau: J^T W = tau
    W = np.linalg.solve(J.transpose(0, 2, 1), tau[..., None])[..., 0]
    return W


def teach(
    physics: ArmPhysics,
    path: TeacherPath,
    *,
    sample_hz: float = 100.0,
    progress: Callable[[float], None] | None = None,
    params: TeachParams | None = None,
    ink=None,
    model: pin.Model | None = None,
    on_step: Callable[[ArmPhysics, bool], None] | None = None,
) -> Episode:
    """Demonstrate ``path`` by dragging the pen of the compliant arm, and record the encoders.

    Parameters
    ----------
    physics : ArmPhysics
        Put in teach mode; left in teach mode with no force when done.
    path : TeacherPath
        The teacher's intended pen path (page mm).
    sample_hz : float
        Encoder sampling rate; must divide the physics rate.
    progress : callable, optional
        Called with the fraction done (0..1) about every 10 %.
    params : TeachParams, optional
    ink : InkRecorder, optional
        Fed from the physics at every step of the recorded part.
    model : pin.Model, optional
        Kinematic model to reuse (default: built from the same MJCF).
    on_step : callable, optional
        Called after every physics step with the physics and whether the step is part of the recorded
        demonstration (False during the teacher's unrecorded approach). The actuator agent streams its
        sensors from here, so the encoder agent samples the demonstration as it happens.

    Returns
    -------
    Episode

    Raises
    ------
    UnreachablePathError
        Before anything moves, if some point of the path is out of reach.
    """
    import time as _time

    prm = params or TeachParams()
    dt = physics.timestep
    ratio = 1.0 / (sample_hz * dt)
    n_sub = int(round(ratio))
    if sample_hz <= 0 or abs(ratio - n_sub) > 1e-6 or n_sub < 1:
        raise ValueError(_ERR_RATE.format(got=sample_hz, rate=1.0 / dt))
    pm = model if model is not None else kin.build_model()
    wall0 = _time.perf_counter()
    check_reachable(physics, path, prm, model=pm)

    R0 = physics.pen_tip_rotation()
    t_grid, world, n_pre = _world_path(physics, path, dt, prm.premove_speed_mm_s)
    vel = np.gradient(world, dt, axis=0)
    W_ff = _feedforward(physics, pm, world, R0, dt) if prm.feedforward else np.zeros((len(world), 6))
    # pressing: a downward force on pen-down, ramped in after touch-down and out before lift-off
    _, R_page = physics.page_placement()
    target = world
    press = _press_envelope(path, t_grid, prm.press_ramp_s, prm.press_lead_s, prm.press_tail_s)[:, None] * (
        -R_page[:, 2] * prm.normal_stiffness * prm.press_depth_mm / 1000.0)

    m, d = physics.model, physics.data
    sid = m.site("pen_tip").id
    jacp = np.zeros((3, m.nv))
    jacr = np.zeros((3, m.nv))
    # anisotropic grip in the page frame: tangential (K, D), normal (Kn, Dn)
    K = R_page @ np.diag([prm.stiffness, prm.stiffness, prm.normal_stiffness]) @ R_page.T
    D = R_page @ np.diag([prm.damping, prm.damping, prm.normal_damping]) @ R_page.T
    Kr, Dr = prm.rot_stiffness, prm.rot_damping
    physics.teach_mode()

    n_rec = len(world) - n_pre
    n_samples = (n_rec - 1) // n_sub + 1
    q_log = np.empty((n_samples, 6))
    c_log = np.zeros(n_samples, dtype=bool)
    f_log = np.zeros(n_samples)
    t_log = np.arange(n_samples) * n_sub * dt
    # teacher's intent at the sample times (benchmark only)
    t_path = path.t - path.t[0]
    tx = np.c_[[np.interp(t_log, t_path, path.xyz_page_mm[:, j]) for j in range(3)]].T
    # the teacher's pen is down on the closed interval [first, last sample] of each stroke
    t_pd = np.zeros(n_samples, dtype=bool)
    for a, b in zip(*_runs(path.pen_down)):
        t_pd |= (t_log >= t_path[a] - 1e-9) & (t_log <= t_path[b - 1] + 1e-9)

    sim0 = physics.time
    next_report = 0.1
    si = 0
    t_rec0 = t_rec1 = None
    for k in range(len(world)):
        kr = k - n_pre
        if kr >= 0 and kr % n_sub == 0:
            if t_rec0 is None:
                t_rec0 = physics.time
            t_rec1 = physics.time
            # encoder sample at the path's time t_log[si] (state consistent after mj_forward)
            q_log[si] = d.qpos
            c_log[si], f_log[si] = physics.pen_contact()
            si += 1
        if kr >= 0 and ink is not None:
            ink.update(physics)
        mujoco.mj_jacSite(m, d, jacp, jacr, sid)
        qv = d.qvel
        R = d.site_xmat[sid].reshape(3, 3)
        f = W_ff[k, :3] + press[k] + K @ (target[k] - d.site_xpos[sid]) + D @ (vel[k] - jacp @ qv)
        tau = W_ff[k, 3:] + Kr * _vee_skew(R0 @ R.T) - Dr * (jacr @ qv)
        physics.apply_pen_tip_wrench(f, tau)
        physics.step()
        if on_step is not None:
            on_step(physics, kr >= 0)
        if progress is not None and kr >= 0 and kr / max(n_rec, 1) >= next_report:
            progress(min(1.0, kr / max(n_rec, 1)))
            next_report += 0.1
    physics.clear_applied()
    if progress is not None:
        progress(1.0)
    return Episode(
        t=t_log,
        q=q_log,
        contact=c_log,
        force=f_log,
        teacher_xyz=tx,
        teacher_pen_down=t_pd,
        sample_hz=float(sample_hz),
        label=path.label,
        digit_id=path.digit_id,
        wall_time_s=_time.perf_counter() - wall0,
        sim_time_s=physics.time - sim0,
        extra={"t_sim_from": t_rec0, "t_sim_to": t_rec1},
    )
