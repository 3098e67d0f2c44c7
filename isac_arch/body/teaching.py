"""Kinesthetic teaching: a simulated teacher DRAGS the tool tip along a path while the arm is compliant.

A task in dm_control's sense: a :class:`TeachingSession` keeps only its parameters and the precomputed
path, and receives the physics. The arm is put in teach mode (gravity compensated, servos off) and the only
thing that moves it is the teacher's wrench at the tool tip
(:meth:`~isac_arch.body.BodyPhysics.apply_tool_wrench`), written each physics step:

    W = W_ff(t) + K (x_des - x) + D (v_des - v) + press(t) * F_press         (6-D: force at the tip, torque)

* the feedback part is a Cartesian impedance (the teacher's grip): position of the tip and
  the tool's orientation, held at the orientation it has when teaching starts (the
  teacher holds it, so the arm's redundancy does not drift);
* ``W_ff`` is the teacher's internal model of the load (humans move familiar loads with a
  learnt feed-forward): the wrench at the tip that would carry the arm along the path,
  ``J^-T tau_ff``, with tau_ff from MuJoCo's inverse dynamics (``mj_inverse``, contacts
  off) along the joint path that realises the pose path. The arm is never set to that joint
  path: it only shapes the force; what the encoders record is what the physics did.
* a redundant arm (more than six joints) holds its own elbow: the tool's pose leaves the elbow's swivel free,
  and in teach mode the arm applies, in the null space of the tool's Jacobian only, the part of the motion's
  inverse dynamics no wrench at the tool makes and a small posture spring to the joint path
  (:meth:`TeachingSession._hold_posture`; never on an arm of six joints);
* the grip is stiffer along the work surface's normal (``normal_stiffness``), and where the path's
  ``press`` is above 0 the teacher adds a force onto the surface, ``press * normal_stiffness *
  press_depth_mm`` (the tool then slides on the surface with friction).

That is the teacher's wrench (:attr:`TeachingSession.grip` ``"wrench"``, a redundant arm's grip). An arm of six
joints or fewer is held by the teacher's HAND instead (``"hand"``): a mocap body welded to the tool frame by a soft
equality constraint inside MuJoCo (:meth:`~isac_arch.body.BodyPhysics.hold_tool`; the constraint's force acts on the
tool's body, so the wrist's sensor feels it), moved along the path ahead of it by what the weld lags (its velocity
and acceleration: the weld's own feed-forward) and, where the path presses, ``hand_depth_mm`` into the surface. A
step is then one write of the hand's position and one ``mj_step``: no wrench in Python, no joint path, no inverse
dynamics (only the reachability check's IK); a long :meth:`TeachingSession.advance` with no observer runs all its
steps in one ``mujoco.rollout`` (the hand's positions as open-loop controls; the tool's contacts and position read
from sensors MuJoCo computes in the same steps, given to ``track``). On the 30 demonstrations of the teaching bench
it records more faithfully than the wrench (FK of the encoders 0.058 mm RMS, worst 0.083, against 0.098 and 0.147;
contact 99.50 % against 99.44 %; what the tool left 0.011 mm against 0.050) at more than twice its speed (teaching
about 35 % of bare mj_step's real-time factor, against 15 %); it presses harder (4.3 N against 1.6 N on average).
Per physics step, relative to bare mj_step at home: the path's grid 0.1, the reachability check 0.7, the steps
(the weld and the tool's contact in MuJoCo's solver) 1.9, the tool's track 0.1; a step at a time in Python 2.5.

The path is the skill's: a :class:`~isac_arch.skills.TeachingPath` (world frame), made by the skill's
teacher. A session advances one physics step per :meth:`TeachingSession.step`, or n per
:meth:`TeachingSession.advance` (the same steps, without recomputing the state's derived quantities after each),
so the actuator agent runs a demonstration inside its control loop (safety checks on, stop and reset answered);
:func:`teach` runs one to the end in one :meth:`~TeachingSession.advance` (benchmarks, tests). The joint
encoders are sampled at ``sample_hz``; :class:`Recording` holds what a robot would log (t, q, contact, force) and,
for benchmarks only, what the teacher meant.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import mujoco
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..skills import TeachingPath
from . import kinematics as kin
from .physics import BodyPhysics

__all__ = ["TeachParams", "Recording", "UnreachablePathError", "TeachingSession", "check_reachable", "teach"]

_ERR_UNREACHABLE = (
    "teaching path point {idx} (t = {t:.3f} s, world xyz = ({x:.1f}, {y:.1f}, {z:.1f}) mm) is unreachable: {why}. "
    "Move the demonstration closer to the arm or make it smaller."
)
_ERR_RATE = (
    "sample_hz ({got}) must divide the physics rate ({rate:.1f} Hz) into a whole number of steps; "
    "use e.g. 100, 125, 250 or 500 Hz."
)


class UnreachablePathError(ValueError):
    """A point of the teacher's path cannot be reached with the tool held as it is."""

    def __init__(self, message: str, index: int, xyz: NDArray[np.float64]) -> None:
        super().__init__(message)
        #: index of the offending sample in the path
        self.index = index
        #: the offending point (world frame, mm, unless the skill's teacher says otherwise)
        self.xyz = xyz


@dataclass(frozen=True)
class TeachParams:
    """The teacher's grip and pressing (the writing skill's teaching bench tuned them on the ISAC arm).

    Attributes
    ----------
    stiffness : float
        Translational grip stiffness K, N/m.
    damping : float
        Translational damping D, N s/m.
    normal_stiffness, normal_damping : float
        Grip stiffness and damping along the surface's normal, N/m and N s/m: the teacher
        holds the tool's height firmly so the inertial forces of fast moves do not make it
        hop off the surface.
    rot_stiffness, rot_damping : float
        Rotational grip, N m/rad and N m s/rad (keeps the tool's orientation).
    press_depth_mm : float
        Pressing, as a depth below the surface: the teacher adds a force onto it,
        ``normal_stiffness * depth``, where the path presses (ramped over ``press_ramp_s`` after touch-down
        and before lift-off, so the tool lands and leaves exactly when the path says).
    press_ramp_s : float
        Ramp of the pressing force, s.
    press_lead_s, press_tail_s : float
        The pressing starts ramping this long before touch-down, and ends this long after
        the last pressed point, s.
    feedforward : bool
        Use the teacher's internal model (inverse-dynamics feed-forward).
    premove_speed_mm_s : float
        Speed of the unrecorded move bringing the tool to the path's start.
    joint_margin : float
        Reachability: every joint must stay this far (rad) inside its limits.
    surface_margin_mm : float
        Reachability: pressed points must lie this far inside the surface's edges.
    check_every : int
        Reachability: IK on every n-th path sample (plus every stroke's ends).
    nullspace_stiffness, nullspace_damping : float
        A redundant arm only (more than six joints): its own posture hold in the null space of the tool's
        pose, N m/rad and N m s/rad (:meth:`TeachingSession._hold_posture`); an arm of six joints or fewer has
        no such motion and never applies it.
    hand_depth_mm : float
        The hand's grip (:attr:`TeachingSession.grip` ``"hand"``) presses by going this deep below the surface
        where the path presses (ramped as the pressing force above), mm; the grip's stiffness and damping are the
        hand's weld (:meth:`~isac_arch.body.BodyPhysics.hold_tool`), not the ones above, and it has no
        feed-forward: it leads the path by what the weld lags.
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
    surface_margin_mm: float = 2.0
    check_every: int = 10
    nullspace_stiffness: float = 10.0
    nullspace_damping: float = 1.0
    hand_depth_mm: float = 0.05


@dataclass
class Recording:
    """What the encoders recorded of one demonstration, sampled at ``sample_hz``.

    Attributes
    ----------
    t : ndarray of shape (N,)
        Time from the start of the path, s.
    q : ndarray of shape (N, n_joints)
        Joint encoders, rad.
    contact : ndarray of shape (N,), bool
        Tool tip touching the work surface.
    force : ndarray of shape (N,)
        Tip/surface normal force, N.
    teacher_tip : ndarray of shape (N, 3)
        BENCHMARK ONLY, never for learning: the teacher's intended tip position, world frame, m.
    teacher_press : ndarray of shape (N,)
        BENCHMARK ONLY: the teacher's intended pressing, 0..1.
    sample_hz : float
    wall_time_s, sim_time_s : float
        Cost of teaching (including the unrecorded pre-move).
    extra : dict
        ``t_sim_from``, ``t_sim_to``: the simulation time of the first and last recorded sample.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    contact: NDArray[np.bool_]
    force: NDArray[np.float64]
    teacher_tip: NDArray[np.float64]
    teacher_press: NDArray[np.float64]
    sample_hz: float
    wall_time_s: float = 0.0
    sim_time_s: float = 0.0
    extra: dict = field(default_factory=dict)

    def theta(self) -> NDArray[np.float64]:
        """The article's theta_s: joint angles and time, array of shape (N, n_joints + 1)."""
        return np.c_[self.q, self.t]


def _vee_skew(M: NDArray[np.float64]) -> NDArray[np.float64]:
    # rotation vector of a near-identity rotation (first-order log3)
    return 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])


def _check_indices(path: TeachingPath, prm: TeachParams) -> NDArray[np.intp]:
    """The samples :func:`check_reachable` solves: every ``check_every``-th, the last, both sides of every change of
    pressing; sorted."""
    n = len(path.tip)
    edges = np.flatnonzero(np.diff((path.press > 0).astype(int)) != 0)
    return np.unique(np.r_[np.arange(0, n, max(1, prm.check_every)), n - 1, edges, edges + 1])


def _first_unreachable(physics: BodyPhysics, path: TeachingPath, prm: TeachParams, m: pin.Model,
                       idx: NDArray[np.intp], q: NDArray[np.float64], res: NDArray[np.float64],
                       tol: float) -> UnreachablePathError | None:
    """The error of the first sample of ``idx`` (in order) whose IK (``q``, residual ``res``) did not converge or
    ends within ``joint_margin`` of a joint's limits; None when every one is reachable."""
    lo, hi = m.lowerPositionLimit + prm.joint_margin, m.upperPositionLimit - prm.joint_margin
    bad_ik = res >= tol
    bad_lim = np.any((q < lo) | (q > hi), axis=1)
    hit = np.flatnonzero(bad_ik | bad_lim)
    if not hit.size:
        return None
    r = int(hit[0])
    i = int(idx[r])
    x, y, z = path.tip[i] * 1000.0
    if bad_ik[r]:
        why = f"no joint angles put the tool there ({res[r] * 1000:.1f} mm / rad left)"
    else:
        j = int(np.flatnonzero((q[r] < lo) | (q[r] > hi))[0])
        why = (f"joint {physics.model.joint(j).name} would be at {q[r, j]:.3f} rad, within {prm.joint_margin} rad of "
               f"its limits [{m.lowerPositionLimit[j]:.2f}, {m.upperPositionLimit[j]:.2f}]")
    return UnreachablePathError(_ERR_UNREACHABLE.format(idx=i, t=path.t[i], x=x, y=y, z=z, why=why), i,
                                path.tip[i] * 1000.0)


#: IK of the reachability check and of the teacher's joint path: convergence and iteration cap
_IK_TOL, _IK_ITER = 1e-8, 100


def check_reachable(physics: BodyPhysics, path: TeachingPath, params: TeachParams | None = None, *,
                    model: pin.Model | None = None) -> None:
    """Raise :class:`UnreachablePathError` unless the whole path is reachable from the arm's pose now.

    IK of the tool pose (its current orientation) on every ``check_every``-th sample and at every change
    of pressing converges, within the joint limits by ``joint_margin``; the samples are solved along the path
    from the arm's joint angles now (:func:`~isac_arch.body.kinematics.inverse_kinematics_path`), and the first
    one that fails is named. Checked before anything moves.
    """
    prm = params or TeachParams()
    m = model if model is not None else kin.build_model(physics.spec)
    idx = _check_indices(path, prm)
    q, res = kin.inverse_kinematics_path(m, m.createData(), path.tip[idx], physics.tool_rotation(), physics.qpos,
                                         tol=_IK_TOL, max_iter=_IK_ITER)
    err = _first_unreachable(physics, path, prm, m, idx, q, res, _IK_TOL)
    if err is not None:
        raise err


class TeachingSession:
    """One demonstration under way: the teacher drags the tool along ``path``, one physics step per :meth:`step`
    (or many per :meth:`advance`).

    Construction checks reachability (:class:`UnreachablePathError` before anything moves), precomputes
    the grid, the teacher's feed-forward and pressing, and puts the arm in teach mode. Then :meth:`step`
    (or :meth:`advance`) until :attr:`done`, and :meth:`finish` for the :class:`Recording` (or :meth:`abort`).

    Parameters
    ----------
    physics : BodyPhysics
    path : TeachingPath
        Where the teacher drags the tip (world frame); the session first brings the tip to its start in an
        unrecorded approach.
    sample_hz : float
        Encoder sampling rate; must divide the physics rate.
    params : TeachParams, optional
    model : pin.Model, optional
        Kinematic model to reuse (default: built from the same MJCF).
    check : bool, default True
        Check reachability first (False when the teacher already checked the same path from the same pose); the
        check's IK is solved together with the teacher's joint path, in one pass.

    Notes
    -----
    The cost of a demonstration is the physics' own plus the Python of each step, kept small: the teacher's joint
    path is one batched IK along the path (:func:`~isac_arch.body.kinematics.inverse_kinematics_path`) on knots
    ``knot_every`` physics steps apart (``approach_knot_every`` on the approach's smooth line), its inverse
    dynamics is evaluated at the knots and interpolated (the joint path's acceleration is a cubic spline's, linear
    between its knots; every other knot's would not do: on the 30 demonstrations of the teaching bench the FK of the
    encoders went from 0.098 to 2.6 mm RMS), and a step is the grip's wrench written as one affine map of the tool's
    pose and velocity (:attr:`G`, :attr:`C0`) between MuJoCo's ``mj_step1`` and ``mj_step2``: the state's
    positions, contacts and Jacobians are computed once a step, not twice as a full ``mj_forward`` after every
    ``mj_step`` would (that recomputation is done where it is read: at the encoder's samples and once after each
    :meth:`advance`). The same knots every 3 steps as before this was batched; 5 apart cost fidelity (0.100 mm,
    worst 0.168 mm against 0.098 and 0.146). That is the wrench's grip; the hand's (:attr:`grip`, the default on an
    arm of six joints) has no joint path and no Python in its steps (the module's docstring).
    """

    #: spacing of the teacher's joint-path knots (IK and inverse dynamics), physics steps; on the approach
    knot_every: int = 3
    approach_knot_every: int = 15
    #: inverse dynamics every this many physics steps instead of at the knots (0): 1 reproduces the feed-forward
    #: of every step exactly (30 digits: 0.0982 mm, worst 0.1459, ink 0.0495 mm, worst 0.1080, as before the
    #: batching; at the knots 0.0983, 0.1468, 0.0495, 0.1089) at the cost of an mj_inverse every step
    feedforward_every: int = 0
    #: how the teacher holds the tool: "hand" (a hand welded to the tool inside MuJoCo,
    #: :meth:`~isac_arch.body.BodyPhysics.hold_tool`: a step is a write of the hand's position and one mj_step),
    #: "wrench" (the grip's wrench computed each step, with the inverse-dynamics feed-forward), or "auto": the hand
    #: on an arm of six joints or fewer (whose physics has one), the wrench on a redundant arm (which holds its elbow
    #: in the wrench's loop)
    grip: str = "auto"

    def __init__(self, physics: BodyPhysics, path: TeachingPath, *, sample_hz: float = 100.0,
                 params: TeachParams | None = None, model: pin.Model | None = None, check: bool = True) -> None:
        from scipy.interpolate import PchipInterpolator

        prm = self.params = params or TeachParams()
        self.physics = physics
        self.path = path
        dt = physics.timestep
        ratio = 1.0 / (sample_hz * dt)
        self.n_sub = int(round(ratio))
        if sample_hz <= 0 or abs(ratio - self.n_sub) > 1e-6 or self.n_sub < 1:
            raise ValueError(_ERR_RATE.format(got=sample_hz, rate=1.0 / dt))
        self.sample_hz = float(sample_hz)
        pm = model if model is not None else kin.build_model(physics.spec)
        self._wall0 = time.perf_counter()

        self.R0 = physics.tool_rotation()
        # the unrecorded approach (minimum jerk) to the path's start, then the path on the physics grid
        p_start = physics.tool_position()
        p0 = path.tip[0]
        dist = float(np.linalg.norm(p0 - p_start) * 1000.0)
        T_pre = max(0.3, dist / prm.premove_speed_mm_s + 0.2)
        n_pre = int(np.ceil(T_pre / dt))
        s = np.arange(n_pre) / n_pre
        mj = 10 * s**3 - 15 * s**4 + 6 * s**5
        pre = p_start + mj[:, None] * (p0 - p_start)
        t_path = path.t - path.t[0]
        n_path = int(np.floor(t_path[-1] / dt + 1e-9)) + 1
        tp = np.arange(n_path) * dt
        if len(t_path) == n_path and np.array_equal(t_path, tp):  # a path on the physics grid already: itself
            tip, prs = path.tip, path.press
        else:  # PCHIP, not a cubic spline: it keeps a flat coordinate exactly flat (no ringing ahead of a lift)
            tip, prs = PchipInterpolator(t_path, path.tip, axis=0)(tp), np.interp(tp, t_path, path.press)
        self.world = np.r_[pre, tip]
        press = np.r_[np.zeros(n_pre), prs]
        self.n_pre = n_pre
        self.vel = np.gradient(self.world, dt, axis=0)
        # a redundant arm (more than six joints): the tool's pose leaves its elbow free, and the arm holds the
        # joint path's posture in the null space of the tool's Jacobian (below)
        self._redundant = physics.n_joints > 6 and (prm.nullspace_stiffness > 0.0 or prm.nullspace_damping > 0.0)
        if self.grip not in ("auto", "hand", "wrench"):
            raise ValueError(f"grip must be 'auto', 'hand' or 'wrench', got {self.grip!r}")
        self.hand = self.grip == "hand" or (self.grip == "auto" and physics.n_joints <= 6 and physics.has_hand)
        K = len(self.world)
        self.W_ff, self.tau_null = np.zeros((K, 6)), None
        self.q_null = None
        _, R_s = physics.surface_placement()  # the work surface: its normal is the pressing direction
        if self.hand:
            self._init_hand(path, prm, pm, press, R_s, check)
            return
        # the teacher's joint path, with the reachability check in the same pass (UnreachablePathError before
        # anything moves)
        knots = _knots(len(self.world), n_pre, self.knot_every, self.approach_knot_every)
        spline = (_joint_path(physics, pm, self.world, self.R0, dt, knots, n_pre, (path, prm) if check else None)
                  if check or prm.feedforward or self._redundant else None)
        if prm.feedforward:
            self.W_ff, tau_rest = _feedforward_on_grid(
                physics, spline, K, dt, knots if self.feedforward_every <= 0 else
                np.unique(np.r_[np.arange(0, K, self.feedforward_every), K - 1]), pm)
            self.tau_null = tau_rest if self._redundant else None
        self.q_null = spline(np.arange(K) * dt) if self._redundant else None
        self.press = press[:, None] * (-R_s[:, 2] * prm.normal_stiffness * prm.press_depth_mm / 1000.0)
        self.K = R_s @ np.diag([prm.stiffness, prm.stiffness, prm.normal_stiffness]) @ R_s.T
        self.D = R_s @ np.diag([prm.damping, prm.damping, prm.normal_damping]) @ R_s.T
        m, d = physics.model, physics.data
        self._sid = sid = m.site(physics.spec.tool).id
        self._body = body = int(m.site_bodyid[sid])
        # the grip as one affine map of the tool's state s = (x, vec R, w, v) (position, rotation, angular and
        # linear velocity, world axes): (W, a) = C0[k] - G s, with
        #   f   = W_ff + press + K (x_des - x) + D (v_des - v)
        #   tau = W_ff + rot_stiffness vee(R0 R^T) - rot_damping w,   vee(R0 R^T) = L vec(R), linear in R
        #   a   = x - (the tool body's centre of mass) = R c,           c constant in the tool's frame
        L = np.stack([_vee_skew(self.R0 @ np.eye(9)[j].reshape(3, 3).T) for j in range(9)], axis=1)
        R_site = np.zeros(9)
        mujoco.mju_quat2Mat(R_site, m.site_quat[sid])
        c = R_site.reshape(3, 3).T @ (m.site_pos[sid] - m.body_ipos[body])
        self.G = np.zeros((9, 18))
        self.G[:3, 0:3] = self.K
        self.G[:3, 15:18] = self.D
        self.G[3:6, 3:12] = -prm.rot_stiffness * L
        self.G[3:6, 12:15] = prm.rot_damping * np.eye(3)
        self.G[6:9, 3:12] = -np.kron(np.eye(3), c)  # a = R c, row i: sum_j R[i, j] c[j]
        self._G_neg = -self.G
        self.C0 = np.c_[self.W_ff[:, :3] + self.press + self.world @ self.K.T + self.vel @ self.D.T, self.W_ff[:, 3:],
                        np.zeros((K, 3))]
        self._J = np.zeros((6, m.nv))
        self._jacp, self._jacr = self._J[:3], self._J[3:]  # views: mj_jacSite fills both halves of _J
        self._s = np.zeros(18)
        self._w = np.zeros(9)
        self._start()

    def _start(self) -> None:
        """The encoders' logs, and the arm in teach mode (held by the hand, with the hand's grip)."""
        physics, dt = self.physics, self.physics.timestep
        n_rec = len(self.world) - self.n_pre
        n_samples = (n_rec - 1) // self.n_sub + 1
        self.q_log = np.empty((n_samples, physics.n_joints))
        self.c_log = np.zeros(n_samples, dtype=bool)
        self.f_log = np.zeros(n_samples)
        self.t_log = np.arange(n_samples) * self.n_sub * dt
        self.n_rec = n_rec
        self.k = 0
        self._si = 0
        self._sim0 = physics.time
        self.t_sim_from: float | None = None
        self.t_sim_to: float | None = None
        self._K = len(self.world)
        physics.teach_mode()
        if self.hand:
            physics.hold_tool(self.R0)
            self._hand_view = physics.data.mocap_pos[physics._hand_mocap]  # a view into MuJoCo's buffer
        mujoco.mj_forward(physics.model, physics.data)  # the state's derived quantities, as the first step reads
        self._fresh = True  # derived quantities (poses, contacts and their forces) match qpos and the wrench held

    def _init_hand(self, path: TeachingPath, prm: TeachParams, pm: pin.Model, press: NDArray, R_s: NDArray,
                   check: bool) -> None:
        """The hand's grip: the hand's path (:attr:`hand_path`), and the reachability check (IK of its samples
        along the path, :func:`check_reachable`; no joint path, no inverse dynamics).

        MuJoCo's weld pulls the tool frame to the hand with the reference acceleration ``-b v - k r`` (``b = 2 /
        (d tc)``, ``k = 1 / (d tc^2)``, ``d`` its impedance, ``tc`` its time constant, critically damped); a hand
        ahead of the teacher's point by ``(b v_des + a_des) / k`` makes it ``a_des - b (v - v_des) - k (x -
        x_des)``: the tool tracks the point with the path's own velocity and acceleration, as a feed-forward would.
        Where the path presses, the hand goes ``hand_depth_mm`` below it, along the surface's normal."""
        from .physics import HAND_IMPEDANCE

        ph = self.physics
        if check:
            check_reachable(ph, path, prm, model=pm)
        dt = ph.timestep
        tc, dimp = ph.hand_timeconst, HAND_IMPEDANCE
        acc = np.gradient(self.vel, dt, axis=0)
        #: where the hand holding the tool is at each physics step (world, m)
        self.hand_path = (self.world + (2.0 * tc) * self.vel + (dimp * tc * tc) * acc
                          + press[:, None] * (-R_s[:, 2] * prm.hand_depth_mm / 1000.0))
        self._start()

    @property
    def done(self) -> bool:
        return self.k >= len(self.world)

    @property
    def recording(self) -> bool:
        """True once the approach is over: the step about to run is part of the demonstration."""
        return self.k >= self.n_pre

    @property
    def progress(self) -> float:
        return min(1.0, max(0.0, (self.k - self.n_pre) / max(self.n_rec, 1)))

    def step(self) -> bool:
        """One physics step of the teacher's drag; False when the path is over (nothing done then).

        Afterwards every query of the physics matches its state (as after :meth:`BodyPhysics.step`)."""
        return self.advance(1) > 0

    #: with the hand's grip, an :meth:`advance` of at least this many steps and no ``observe`` runs in one
    #: ``mujoco.rollout`` (the steps in C: the same steps, bit for bit)
    rollout_from: int = 64

    def advance(self, n: int, observe: Callable[[BodyPhysics], None] | None = None,
                track: Callable[[NDArray, NDArray, NDArray], None] | None = None) -> int:
        """Up to ``n`` physics steps of the teacher's drag (fewer where the path ends); returns how many ran.

        The same steps as ``n`` calls of :meth:`step`, the encoder samples and the physics' state the same,
        without recomputing the state's derived quantities after every step (only at the encoder's samples and
        at the end: afterwards every query matches the state).

        Parameters
        ----------
        n : int
            Physics steps.
        observe : callable, optional
            ``observe(physics)`` after each step of the recorded part (an observer's ``update``, e.g. a recorder of what the tool left), with the
            physics as ``mj_step2`` leaves it: the derived quantities (the tool's pose, its contacts and their
            forces) are those of the state the step started from, the pose the encoders read at that step, with
            the teacher's wrench of that step applied; ``qpos`` and the clock are already the next step's. It may
            only read the physics.
        track : callable, optional
            ``track(t, touching, on_surface_mm)`` once, with the tool at each recorded step of the call (the states
            ``observe`` would see): their times (N,), whether the tool touches the default surface (N,) (contact
            force above the body's threshold, or in the surface) and where it is on it, (N, 3) mm. Without
            ``observe``, the hand's grip runs the steps of a long call in one ``mujoco.rollout``.
        """
        ph = self.physics
        m, d = ph.model, ph.data
        k = k0 = self.k
        if (n == 1 and self.hand and observe is None and track is None and k < self._K
                and k != self.n_pre + self._si * self.n_sub):  # one step between samples (the actuator's loop)
            self._hand_view[:] = self.hand_path[k]
            mujoco.mj_step(m, d)
            self.k = k + 1
            mujoco.mj_forward(m, d)
            return 1
        k_end = min(k + int(n), len(self.world))
        if k >= k_end:
            return 0
        # a rollout reads the tool's contacts and position from the sensors BodyPhysics adds (a body with a surface)
        roll = self.hand and observe is None and k_end - k >= self.rollout_from and ph._tc_adr is not None
        if track is not None and not roll:
            return self._advance_tracked(n, observe, track)
        if self.hand:
            if roll:
                return self._rollout_hand(k_end, track)
            return self._advance_hand(k_end, observe)
        step1, step2, forward, jac_site, obj_vel = (mujoco.mj_step1, mujoco.mj_step2, mujoco.mj_forward,
                                                    mujoco.mj_jacSite, mujoco.mj_objectVelocity)
        site = mujoco.mjtObj.mjOBJ_SITE
        sid, jacp, jacr, s, w, C0 = self._sid, self._jacp, self._jacr, self._s, self._w, self.C0
        s_x, s_R, s_vel = s[0:3], s[3:12], s[12:18]
        x, R = d.site_xpos[sid], d.site_xmat[sid]  # views into MuJoCo's buffers
        G_dot = self._G_neg.dot  # the method: np.dot's Python-level dispatch costs more than the product
        xf = d.xfrc_applied[self._body]
        n_pre, n_sub = self.n_pre, self.n_sub
        redundant = self._redundant
        fresh = self._fresh
        next_sample = n_pre + self._si * n_sub
        while k < k_end:
            if k == next_sample:
                if not fresh:
                    forward(m, d)  # the encoders read a state whose contact forces are solved
                self._sample()
                next_sample += n_sub
            elif not fresh:
                step1(m, d)  # positions, contacts, Jacobians, velocities of this state
            fresh = False
            s_x[:] = x
            s_R[:] = R
            obj_vel(m, d, site, sid, s_vel, 0)  # the tool's (angular, linear) velocity, world axes
            G_dot(s, out=w)  # w = C0[k] - G s, G kept negated (an in-place add costs less than a ufunc's out=)
            w += C0[k]
            f0, f1, f2, t0, t1, t2, a0, a1, a2 = w.tolist()
            # the wrench at the tool frame written at the tool body's centre of mass, a = tool - centre of mass
            # (BodyPhysics.apply_tool_wrench)
            xf[:] = (f0, f1, f2, t0 + a1 * f2 - a2 * f1, t1 + a2 * f0 - a0 * f2, t2 + a0 * f1 - a1 * f0)
            if redundant:
                jac_site(m, d, jacp, jacr, sid)
                self._hold_posture(k)
            step2(m, d)
            if observe is not None and k >= n_pre:
                observe(ph)
            k += 1
        self.k = k
        forward(m, d)  # every query after this call matches the state (as BodyPhysics.step leaves it)
        self._fresh = True
        return k_end - k0

    def _advance_tracked(self, n: int, observe: Callable[[BodyPhysics], None] | None,
                         track: Callable[[NDArray, NDArray, NDArray], None]) -> int:
        """:meth:`advance` with ``track`` fed from the physics' queries after each recorded step."""
        ts: list[float] = []
        touch: list[bool] = []
        xyz: list[NDArray] = []

        def both(ph: BodyPhysics) -> None:
            ts.append(ph.time - ph.timestep)  # the state the step started from
            touch.append(ph.tool_touches())
            xyz.append(ph.tool_on_surface())
            if observe is not None:
                observe(ph)

        ran = self.advance(n, both)
        track(np.asarray(ts), np.asarray(touch, dtype=bool), np.asarray(xyz).reshape(-1, 3))
        return ran

    def _rollout_hand(self, k_end: int, track: Callable[[NDArray, NDArray, NDArray], None] | None) -> int:
        """:meth:`advance` held by the hand, the steps in one ``mujoco.rollout`` (the hand's positions its open-loop
        controls, the warm start carried in: the same steps as :meth:`_advance_hand`'s); the encoders' samples read
        from the states it returns and their sensors (the tool's contact sensor, as :meth:`_sample` reads the
        contacts of the state a step starts from)."""
        from mujoco import rollout

        ph = self.physics
        m, d = ph.model, ph.data
        k0 = self.k
        S = mujoco.mjtState
        full = S.mjSTATE_FULLPHYSICS
        st0 = np.empty(mujoco.mj_stateSize(m, full))
        mujoco.mj_getState(m, d, st0, full)
        if getattr(self, "_hand_ctrl", None) is None:
            # the user inputs a rollout sets each step: the hand's weld on, its position, its orientation
            self._ctrl_spec = S.mjSTATE_EQ_ACTIVE | S.mjSTATE_MOCAP_POS | S.mjSTATE_MOCAP_QUAT
            eq = np.zeros(m.neq)
            eq[:] = d.eq_active
            mpos = np.repeat(d.mocap_pos.ravel()[None], len(self.world), axis=0)
            j = ph._hand_mocap
            mpos[:, 3 * j: 3 * j + 3] = self.hand_path
            self._hand_ctrl = np.c_[np.tile(eq, (len(self.world), 1)), mpos,
                                    np.tile(d.mocap_quat.ravel(), (len(self.world), 1))]
        state, sens = rollout.rollout(m, d, st0, self._hand_ctrl[None, k0:k_end], control_spec=self._ctrl_spec,
                                      initial_warmstart=d.qacc_warmstart[None].copy())
        state, sens = state[0], sens[0]
        nq = m.nq
        # the state each step started from: the first is the one now, then every one the rollout returned but its last
        start = np.concatenate((st0[None], state[:-1]))
        touching, force, inside = ph.tool_contacts_of(sens)
        n_pre, n_sub = self.n_pre, self.n_sub
        first = n_pre + self._si * n_sub  # the next sample's step
        rows = np.arange(first, k_end, n_sub) - k0
        if rows.size:
            si = self._si
            self.q_log[si: si + rows.size] = start[rows, 1: 1 + nq]
            self.c_log[si: si + rows.size] = touching[rows]
            self.f_log[si: si + rows.size] = force[rows]
            if self.t_sim_from is None:
                self.t_sim_from = float(start[rows[0], 0])
            self.t_sim_to = float(start[rows[-1], 0])
            self._si = si + rows.size
        if track is not None:
            rec = slice(max(k0, n_pre) - k0, k_end - k0)
            track(start[rec, 0].copy(), touching[rec] | inside[rec],
                  ph.world_to_surface(ph.tool_positions_of(sens[rec])))
        self.k = k_end
        mujoco.mj_forward(m, d)  # every query after this call matches the state (as BodyPhysics.step leaves it)
        self._fresh = True
        return k_end - k0

    def _advance_hand(self, k_end: int, observe: Callable[[BodyPhysics], None] | None) -> int:
        """:meth:`advance` held by the hand: a step moves the hand to its point and runs ``mj_step``; an encoder
        sample reads the joints before that step, the contact after it (``mj_step`` leaves the contacts and their
        forces of the state it started from: the same sample as :meth:`_sample`'s)."""
        ph = self.physics
        m, d = ph.model, ph.data
        k = k0 = self.k
        step = mujoco.mj_step
        hand = d.mocap_pos[ph._hand_mocap]  # a view into MuJoCo's buffer
        P = self.hand_path
        qpos, q_log, c_log, f_log, contact = d.qpos, self.q_log, self.c_log, self.f_log, ph.tool_contact
        n_pre, n_sub = self.n_pre, self.n_sub
        si = self._si
        next_sample = n_pre + si * n_sub
        obs_from = max(k, n_pre) if observe is not None else k_end
        while k < k_end:
            if k == next_sample:
                hand[:] = P[k]
                t = d.time
                if self.t_sim_from is None:
                    self.t_sim_from = t
                self.t_sim_to = t
                q_log[si] = qpos
                step(m, d)
                c_log[si], f_log[si] = contact()
                si += 1
                next_sample += n_sub
                if k >= obs_from:
                    observe(ph)
                k += 1
                continue
            # the steps up to the next sample, without a test each
            stop = min(k_end, next_sample)
            if k < obs_from:
                for row in P[k:min(stop, obs_from)]:
                    hand[:] = row
                    step(m, d)
                k = min(stop, obs_from)
            if k < stop:
                for row in P[k:stop]:
                    hand[:] = row
                    step(m, d)
                    observe(ph)
                k = stop
        self._si = si
        self.k = k
        mujoco.mj_forward(m, d)  # every query after this call matches the state (as BodyPhysics.step leaves it)
        self._fresh = True
        return k_end - k0

    def _sample(self) -> None:
        """The encoders' sample at the path's time ``t_log[si]`` (the state's derived quantities are current)."""
        ph = self.physics
        t = ph.time
        if self.t_sim_from is None:
            self.t_sim_from = t
        self.t_sim_to = t
        self.q_log[self._si] = ph.data.qpos
        self.c_log[self._si], self.f_log[self._si] = ph.tool_contact()
        self._si += 1

    def _hold_posture(self, k: int) -> None:
        """A redundant arm's own posture hold in teach mode (n_joints > 6 only), as a hand-guided redundant robot
        holds its elbow: a joint spring to the joint path's posture, projected into the null space of the tool's
        Jacobian, ``tau_n = (I - J+ J) (tau_rest + K_n (q_path - q) - D_n qd)``, so it moves the elbow, not the
        tool (the teacher's grip keeps that); ``tau_rest`` is the part of the joint path's inverse dynamics no
        wrench at the tool makes (the feed-forward's least-squares residual). Without it the elbow's swivel, which
        no wrench at the tool reaches, drifts with the arm's dynamics, and the feed-forward made for the joint path
        misses the arm that moved (arm7, 20 demonstrations: FK of the encoders 0.34 mm RMS from the teacher's path
        and the tool on the surface at 88 % of the samples taught in contact without it; 0.12 mm and 98 % with it)."""
        d, prm = self.physics.data, self.params
        J = self._J  # the tool's Jacobian at this state (advance computed it)
        q = d.qpos
        t0 = prm.nullspace_stiffness * (self.q_null[k] - q) - prm.nullspace_damping * d.qvel
        if self.tau_null is not None:
            t0 = t0 + self.tau_null[k]  # the arm's own feed-forward of the joint path's null-space motion
        # (I - J+ J) t0 with J+ = J^T (J J^T)^-1: the projector onto the null space, whatever the rows' units
        d.qfrc_applied[:] = t0 - J.T @ np.linalg.solve(J @ J.T, J @ t0)

    def abort(self) -> None:
        """Let go of the arm (the demonstration is not finished: nothing is recorded)."""
        self.physics.clear_applied()
        self.k = len(self.world)

    def finish(self) -> Recording:
        """Let go of the arm and return what the encoders recorded (the session must be done)."""
        self.physics.clear_applied()
        path, t_log = self.path, self.t_log
        t_path = path.t - path.t[0]
        tip = np.c_[[np.interp(t_log, t_path, path.tip[:, j]) for j in range(3)]].T
        press = np.interp(t_log, t_path, path.press)
        n = self._si
        return Recording(t=t_log[:n], q=self.q_log[:n], contact=self.c_log[:n], force=self.f_log[:n],
                         teacher_tip=tip[:n], teacher_press=press[:n], sample_hz=self.sample_hz,
                         wall_time_s=time.perf_counter() - self._wall0, sim_time_s=self.physics.time - self._sim0,
                         extra={"t_sim_from": self.t_sim_from, "t_sim_to": self.t_sim_to})


def teach(physics: BodyPhysics, path: TeachingPath, *, sample_hz: float = 100.0,
          params: TeachParams | None = None, model: pin.Model | None = None,
          on_step: Callable[[BodyPhysics, bool], None] | None = None) -> Recording:
    """Run a whole demonstration of ``path`` (see :class:`TeachingSession`) and return its :class:`Recording`.

    ``on_step(physics, recording)`` is called after every physics step (an observer's update, say), with every
    query of the physics matching its state; without it the demonstration runs in one :meth:`TeachingSession.advance`.
    """
    session = TeachingSession(physics, path, sample_hz=sample_hz, params=params, model=model)
    if on_step is None:
        session.advance(len(session.world))
    while not session.done:
        recording = session.recording
        session.step()
        on_step(physics, recording)
    return session.finish()


def _knots(K: int, n_pre: int, every: int, approach_every: int) -> NDArray[np.intp]:
    """The joint path's knots on a grid of K points: every ``every``-th point (counted from the grid's start), and
    only every ``approach_every``-th in the approach's first ``n_pre`` points (a minimum-jerk line, smooth: its
    cubic spline needs fewer), the first and the last."""
    e, ea = max(1, int(every)), max(1, int(approach_every))
    path_knots = np.arange(0, K, e)
    first = path_knots[np.searchsorted(path_knots, max(0, n_pre - ea))] if n_pre > ea else 0
    return np.unique(np.r_[np.arange(0, first, ea), path_knots[path_knots >= first], K - 1])


def _joint_path(physics: BodyPhysics, model: pin.Model, world: NDArray, R0: NDArray, dt: float,
                knots: NDArray[np.intp], n_pre: int, check: tuple[TeachingPath, TeachParams] | None = None
                ) -> Callable[..., NDArray]:
    """The joint path realising the pose path (tool at ``world``, orientation ``R0``) on the physics grid: a cubic
    spline ``spline(t, nu=0)`` (q, qd, qdd at times t from the start, each of shape (len(t), n_joints)) through IK
    at the grid points ``knots`` (:func:`_knots`), solved along the path from the arm's joint angles now. The
    internal model needs no more accuracy (the joint path's inverse dynamics only shapes the teacher's force).

    With ``check = (path, params)`` (the path ``world`` follows after its ``n_pre`` steps of approach), the
    reachability check of :func:`check_reachable` is solved in the same pass (its samples merged into the knots'
    order by time) and :class:`UnreachablePathError` raised for the first that fails."""
    from scipy.interpolate import CubicSpline

    t_knots = knots * dt
    p, t = world[knots], t_knots
    if check is not None:
        path, prm = check
        idx = _check_indices(path, prm)
        t_check = n_pre * dt + (path.t[idx] - path.t[0])
        # a check sample that is a knot (a path on the physics grid) is solved once
        at = np.clip(np.searchsorted(t_knots, t_check - 1e-9), 0, len(knots) - 1)
        same = (np.abs(t_knots[at] - t_check) < 1e-9) & np.all(np.abs(p[at] - path.tip[idx]) < 1e-12, axis=1)
        extra = np.flatnonzero(~same)
        p, t = np.r_[p, path.tip[idx[extra]]], np.r_[t, t_check[extra]]
        rows = np.where(same, at, 0)
        rows[extra] = len(knots) + np.arange(extra.size)
    order = np.argsort(t, kind="stable")
    q = np.empty((len(p), physics.n_joints))
    res = np.empty(len(p))
    q[order], res[order] = kin.inverse_kinematics_path(model, model.createData(), p[order], R0, physics.qpos,
                                                       tol=_IK_TOL, max_iter=_IK_ITER)
    if check is not None:
        err = _first_unreachable(physics, path, prm, model, idx, q[rows], res[rows], _IK_TOL)
        if err is not None:
            raise err
        q = q[: len(knots)]
    return CubicSpline(t_knots, q, axis=0)


def _feedforward_on_grid(physics: BodyPhysics, spline: Callable[..., NDArray], K: int, dt: float,
                         at: NDArray[np.intp], model: pin.Model | None = None) -> tuple[NDArray, NDArray | None]:
    """:func:`_feedforward` of the joint path evaluated at the grid points ``at`` (its knots, say), linearly
    interpolated onto the grid's K points: the joint path's acceleration is a cubic spline's, linear between its
    knots, and its pose changes little in a few milliseconds."""
    ta = at * dt
    W, tau = _feedforward(physics, (spline(ta), spline(ta, 1), spline(ta, 2)), model)
    tg = np.arange(K) * dt

    def interp(Y: NDArray) -> NDArray:
        return np.stack([np.interp(tg, ta, Y[:, j]) for j in range(Y.shape[1])], axis=1)

    return interp(W), (None if tau is None else interp(tau))


def _feedforward(physics: BodyPhysics, joint_path: tuple[NDArray, NDArray, NDArray], model: pin.Model | None = None
                 ) -> tuple[NDArray, NDArray | None]:
    """Teacher's internal model: the tool wrench (K, 6) carrying the arm along the joint path (:func:`_joint_path`);
    and the joint torque (K, n_joints) of that motion no wrench at the tool makes (None for six joints; a redundant
    arm applies it itself). With ``model`` (the same arm's :func:`~isac_arch.body.kinematics.build_model`) the
    tool's Jacobians come from it, all at once; else from MuJoCo, one a point."""
    qs, qd, qdd = joint_path
    K = len(qs)
    mm = physics.model
    md = mujoco.MjData(mm)
    saved = mm.opt.disableflags
    mm.opt.disableflags = saved | mujoco.mjtDisableBit.mjDSBL_CONTACT
    n = physics.n_joints
    chain = kin._ToolChain.of(model) if model is not None else None
    J = chain.placement_and_jacobian(qs)[2] if chain is not None else np.empty((K, 6, n))
    tau = np.empty((K, n))
    jac = np.zeros((6, n))
    sid = mm.site(physics.spec.tool).id
    inverse, jac_site = mujoco.mj_inverse, mujoco.mj_jacSite
    qpos, qvel, qacc, qfrc = md.qpos, md.qvel, md.qacc, md.qfrc_inverse
    try:
        for k in range(K):
            qpos[:] = qs[k]
            qvel[:] = qd[k]
            qacc[:] = qdd[k]
            inverse(mm, md)
            if chain is None:
                jac_site(mm, md, jac[:3], jac[3:], sid)
                J[k] = jac
            # qfrc_inverse already has the passive forces (damping, gravcomp) taken off
            tau[k] = qfrc
    finally:
        mm.opt.disableflags = saved
    # the wrench at the tool producing tau: J^T W = tau (least squares for a redundant arm: the part of tau in
    # J^T's null space, motion the tool's wrench cannot make, is left to the arm)
    if n == 6:
        W = np.linalg.solve(J.transpose(0, 2, 1), tau[..., None])[..., 0]
        return W, None
    W = (np.linalg.pinv(J.transpose(0, 2, 1)) @ tau[..., None])[..., 0]
    # what the wrench leaves, in the Jacobian's null space: the redundant arm's own part (_hold_posture)
    return W, tau - (J.transpose(0, 2, 1) @ W[..., None])[..., 0]
