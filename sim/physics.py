"""MuJoCo physics of the simulated ISAC right arm (dm_control's ``Physics`` idea).

:class:`ArmPhysics` owns one ``MjModel`` (made only by ``MjModel.from_xml_path``) and
one ``MjData`` and offers named queries (``pen_tip()``, ``pen_contact()``,
``wrist_wrench()``...) and a control interface with two modes:

* ``"position"``: joint servos (PD, written as affine position actuators evaluated by
  MuJoCo, their damping integrated implicitly by ``implicitfast``); gravity is cancelled
  by the bodies' ``gravcomp``;
* ``"teach"``: compliant; gravity compensated, no servo. The arm moves only because
  something pushes it (:meth:`ArmPhysics.apply_pen_tip_wrench`, e.g. the teacher in
  :mod:`isac_sim.teaching`).

Every array returned is a copy: MuJoCo changes its buffers in place.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ARM_XML",
    "JOINT_NAMES",
    "HOME_Q",
    "WRITING_BAND_MM",
    "PAGE_SIZE_MM",
    "CONTACT_THRESHOLD_N",
    "DEFAULT_KP",
    "DEFAULT_KD",
    "ArmPhysics",
]

#: The one MJCF of the arm (MuJoCo and Pinocchio both load it).
ARM_XML: Path = Path(__file__).with_name("arm.xml")

JOINT_NAMES: tuple[str, ...] = ("sh_flex", "sh_abd", "sh_rot", "elbow", "wr_flex", "wr_dev")

#: Home pose: pen tip ~5 mm above the page at the centre of the writing band, elbow bent,
#: every joint well inside its limits (found by regularised IK, see tests/sim).
HOME_Q: NDArray[np.float64] = np.array([0.175, 0.282, -0.339, 1.597, -0.343, -0.134])

#: A4 page, mm (x right, y away from the body).
PAGE_SIZE_MM: tuple[float, float] = (210.0, 297.0)

#: Writing band on the page, mm: (x_min, y_min, x_max, y_max); 150 x 60 mm. A 40 mm digit
#: anywhere inside it is reachable with the home pen orientation and joint margin.
WRITING_BAND_MM: tuple[float, float, float, float] = (30.0, 120.0, 180.0, 180.0)

#: Normal force above which the pen counts as touching the paper.
CONTACT_THRESHOLD_N: float = 0.02

#: Default servo gains for position mode, per joint (N m / rad and N m s / rad).
DEFAULT_KP: NDArray[np.float64] = np.array([400.0, 400.0, 250.0, 200.0, 60.0, 60.0])
DEFAULT_KD: NDArray[np.float64] = np.array([20.0, 20.0, 12.0, 8.0, 2.0, 2.0])

_ERR_SHAPE = "{name} must have shape {expected}, got shape {got}; pass one value per joint ({joints})."
_ERR_MODE = "mode must be 'position' or 'teach', got {got!r}."
_ERR_STEPS = "n (number of physics steps) must be a positive integer, got {got!r}."
_ERR_NOT_ARM = (
    "{path} does not describe the ISAC arm: expected joints {expected}, got {got}; "
    "load sim/arm.xml or a file with the same joints, sites 'pen_tip', 'paper', 'wrist_ft'."
)

Mode = Literal["position", "teach"]


def _as_joint_vector(value: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(len(JOINT_NAMES), float(arr))
    if arr.shape != (len(JOINT_NAMES),):
        raise ValueError(
            _ERR_SHAPE.format(name=name, expected=(len(JOINT_NAMES),), got=arr.shape, joints=", ".join(JOINT_NAMES))
        )
    return arr


class ArmPhysics:
    """The simulated arm: MuJoCo model + data with named queries and two control modes.

    Parameters
    ----------
    xml_path : str or Path, optional
        MJCF file; default :data:`ARM_XML`.

    Attributes
    ----------
    model : mujoco.MjModel
        The model (constant apart from the servo gains this class sets).
    data : mujoco.MjData
        The state; read it through the named queries, which return copies.
    """

    def __init__(self, xml_path: str | Path | None = None) -> None:
        path = Path(xml_path) if xml_path is not None else ARM_XML
        self.model: mujoco.MjModel = mujoco.MjModel.from_xml_path(str(path))
        self.data: mujoco.MjData = mujoco.MjData(self.model)
        names = tuple(self.model.joint(i).name for i in range(self.model.njnt))
        if names != JOINT_NAMES:
            raise ValueError(_ERR_NOT_ARM.format(path=path, expected=JOINT_NAMES, got=names))
        m = self.model
        self._tip_site = m.site("pen_tip").id
        self._ft_site = m.site("wrist_ft").id
        self._paper_site = m.site("paper").id
        self._tip_geom = m.geom("pen_tip_geom").id
        self._paper_geom = m.geom("paper").id
        self._hand_body = m.body("hand").id
        self._force_adr = m.sensor_adr[m.sensor("wrist_force").id]
        self._torque_adr = m.sensor_adr[m.sensor("wrist_torque").id]
        self._touch_adr = m.sensor_adr[m.sensor("pen_touch").id]
        self._kp = DEFAULT_KP.copy()
        self._kd = DEFAULT_KD.copy()
        self._mode: Mode = "position"
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._wrench6 = np.zeros(6)
        self.reset()
        # the paper is a static body: its frame is computed once
        self._page_o = self.data.site_xpos[self._paper_site].copy()
        self._page_R = self.data.site_xmat[self._paper_site].reshape(3, 3).copy()

    @classmethod
    def from_xml_path(cls, xml_path: str | Path) -> "ArmPhysics":
        """Make the physics from an MJCF file (dm_control's factory name)."""
        return cls(xml_path)

    # ------------------------------------------------------------------ state
    @property
    def timestep(self) -> float:
        """Physics timestep, s."""
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        """Simulation time, s."""
        return float(self.data.time)

    @property
    def qpos(self) -> NDArray[np.float64]:
        """Joint angles, rad, shape (6,) (copy)."""
        return self.data.qpos.copy()

    @property
    def qvel(self) -> NDArray[np.float64]:
        """Joint velocities, rad/s, shape (6,) (copy)."""
        return self.data.qvel.copy()

    @property
    def joint_limits(self) -> NDArray[np.float64]:
        """Joint ranges, rad, array of shape (6, 2): [lower, upper] per joint (copy)."""
        return self.model.jnt_range.copy()

    @property
    def mode(self) -> Mode:
        """Current control mode: ``"position"`` or ``"teach"``."""
        return self._mode

    def reset(self, q: ArrayLike | None = None, *, keep_clock: bool = False) -> None:
        """Put the arm at rest at ``q`` (default :data:`HOME_Q`), position mode holding ``q``; time 0 unless
        ``keep_clock`` (the simulation clock runs on: what was stamped with it stays in order).

        Parameters
        ----------
        q : array-like of shape (6,), optional
            Joint angles, rad.
        keep_clock : bool, default False
        """
        q_arr = HOME_Q if q is None else _as_joint_vector(q, "q")
        t_keep = float(self.data.time)
        mujoco.mj_resetData(self.model, self.data)
        if keep_clock:
            self.data.time = t_keep
        self.data.qpos[:] = q_arr
        self.data.qvel[:] = 0.0
        self.set_mode("position")
        self.set_joint_targets(q_arr)
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ queries
    def pen_tip(self) -> NDArray[np.float64]:
        """Pen tip position in the world frame, m, shape (3,)."""
        return self.data.site_xpos[self._tip_site].copy()

    def pen_tip_rotation(self) -> NDArray[np.float64]:
        """Orientation of the pen-tip frame in the world, rotation matrix of shape (3, 3)."""
        return self.data.site_xmat[self._tip_site].reshape(3, 3).copy()

    def pen_tip_velocity(self) -> NDArray[np.float64]:
        """Pen tip velocity in world axes, shape (6,): linear (m/s) then angular (rad/s)."""
        res = np.empty(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, self._tip_site, res, 0)
        return np.concatenate((res[3:], res[:3]))  # not np.r_: ten times the cost, and this is per step

    def page_placement(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Page frame in the world: origin (3,), m, and rotation (3, 3) (columns = page axes)."""
        return self._page_o.copy(), self._page_R.copy()

    def world_to_page(self, p_world: ArrayLike) -> NDArray[np.float64]:
        """World points (..., 3) in m to page coordinates (..., 3) in mm (z = height above paper)."""
        return (np.asarray(p_world, dtype=float) - self._page_o) @ self._page_R * 1000.0

    def page_to_world(self, xyz_mm: ArrayLike) -> NDArray[np.float64]:
        """Page coordinates (..., 3) in mm to world points (..., 3) in m."""
        return self._page_o + (np.asarray(xyz_mm, dtype=float) / 1000.0) @ self._page_R.T

    def pen_tip_on_page(self) -> NDArray[np.float64]:
        """Pen tip in the page frame, mm, shape (3,): x right, y up the page, z above the paper."""
        return self.world_to_page(self.data.site_xpos[self._tip_site])

    def pen_contact(self) -> tuple[bool, float]:
        """Whether the pen touches the paper, and the normal force, N.

        Returns
        -------
        touching : bool
            Normal force above :data:`CONTACT_THRESHOLD_N`.
        force : float
            Sum of the normal forces of the pen-tip/paper contacts, N.
        """
        d = self.data
        total = 0.0
        for i in self._tip_paper_contacts():
            mujoco.mj_contactForce(self.model, d, i, self._wrench6)
            total += float(self._wrench6[0])
        return total > CONTACT_THRESHOLD_N, total

    def _tip_paper_contacts(self) -> list[int]:
        """Indices of the current contacts between the pen's tip and the paper."""
        d, tip, paper = self.data, self._tip_geom, self._paper_geom
        return [i for i in range(d.ncon) if {int(d.contact[i].geom1), int(d.contact[i].geom2)} == {tip, paper}]

    def pen_in_paper(self) -> bool:
        """Whether the pen's tip is in the paper (a tip/paper contact with penetration), whatever the force.

        The ink's criterion: MuJoCo's soft contact can report no normal force for one step while the tip
        stays 0.2 mm deep, where the friction turns at a stroke's sharp reversal (the cusp of a 1 with a
        lead-in tick). A real pen that deep in the paper leaves ink; judged by the force alone the stroke
        broke in two there (issue 13)."""
        return any(self.data.contact[i].dist < 0.0 for i in self._tip_paper_contacts())

    def touch(self) -> float:
        """Reading of the pen-tip ``touch`` sensor, N (all contacts within the tip site)."""
        return float(self.data.sensordata[self._touch_adr])

    def wrist_wrench(self) -> NDArray[np.float64]:
        """Wrist force-torque sensor, shape (6,): force (N) then torque (N m), in the wrist site frame."""
        d = self.data.sensordata
        # not np.r_ (ten times the cost): the actuator and the rehearsal read it every control step
        return np.concatenate((d[self._force_adr : self._force_adr + 3], d[self._torque_adr : self._torque_adr + 3]))

    # ------------------------------------------------------------------ control
    def set_mode(self, mode: Mode) -> None:
        """Switch between ``"position"`` (joint servos) and ``"teach"`` (compliant, no servo)."""
        if mode not in ("position", "teach"):
            raise ValueError(_ERR_MODE.format(got=mode))
        self._mode = mode
        self._apply_gains()
        self.clear_applied()

    def teach_mode(self) -> None:
        """Compliant mode: gravity compensated, servos off; the arm moves only when dragged."""
        self.set_mode("teach")

    def position_mode(self) -> None:
        """Joint-servo mode, holding the current joint angles until new targets come."""
        self.set_mode("position")
        self.set_joint_targets(self.data.qpos)

    def _apply_gains(self) -> None:
        m = self.model
        on = self._mode == "position"
        kp = self._kp if on else np.zeros(6)
        kd = self._kd if on else np.zeros(6)
        # affine actuator: force = kp * ctrl - kp * q - kd * qdot
        m.actuator_gainprm[:, 0] = kp
        m.actuator_biasprm[:, 0] = 0.0
        m.actuator_biasprm[:, 1] = -kp
        m.actuator_biasprm[:, 2] = -kd

    def set_joint_targets(self, q: ArrayLike, qd: ArrayLike | None = None, tau: ArrayLike | None = None) -> None:
        """Joint setpoints for position mode.

        Parameters
        ----------
        q : array-like of shape (6,)
            Target joint angles, rad.
        qd : array-like of shape (6,), optional
            Target joint velocities, rad/s (velocity feed-forward: torque
            ``kp (q - q_meas) + kd (qd - qd_meas)``).
        tau : array-like of shape (6,), optional
            Torque feed-forward, N m, added to the PD law (e.g. inverse dynamics of the planned motion).
        """
        q_arr = _as_joint_vector(q, "q")
        ctrl = q_arr.copy()
        kp = np.maximum(self._kp, 1e-12)
        if qd is not None:
            ctrl = ctrl + self._kd / kp * _as_joint_vector(qd, "qd")
        if tau is not None:
            # the affine servo's force is kp (ctrl - q) - kd qdot: an offset of tau / kp adds tau
            ctrl = ctrl + _as_joint_vector(tau, "tau") / kp
        self.data.ctrl[:] = ctrl

    def apply_pen_tip_wrench(self, force: ArrayLike, torque: ArrayLike | None = None) -> None:
        """Push the hand with a wrench acting AT THE PEN TIP (world axes), held until changed.

        Written into ``xfrc_applied`` of the hand body (which MuJoCo applies at the body's
        centre of mass), so the wrist force-torque sensor feels it.

        Parameters
        ----------
        force : array-like of shape (3,)
            Force at the pen tip, N, world axes.
        torque : array-like of shape (3,), optional
            Torque, N m, world axes.
        """
        f0, f1, f2 = (float(x) for x in force)
        a0, a1, a2 = (self.data.site_xpos[self._tip_site] - self.data.xipos[self._hand_body]).tolist()
        xf = self.data.xfrc_applied[self._hand_body]
        xf[:3] = (f0, f1, f2)
        # moment of the tip force about the centre of mass (a x f, written out: np.cross is slow)
        xf[3:] = (a1 * f2 - a2 * f1, a2 * f0 - a0 * f2, a0 * f1 - a1 * f0)
        if torque is not None:
            xf[3:] += np.asarray(torque, dtype=float)

    def clear_applied(self) -> None:
        """Remove every external force (teacher's wrench)."""
        self.data.xfrc_applied[:] = 0.0
        self.data.qfrc_applied[:] = 0.0

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` timesteps (controls and applied forces held)."""
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(_ERR_STEPS.format(got=n))
        if n == 1:
            mujoco.mj_step(self.model, self.data)
        else:
            mujoco.mj_step(self.model, self.data, nstep=int(n))
        # mj_step leaves positions-derived quantities (site poses, contacts, sensors) at the
        # state *before* its integration; recompute them so every query matches qpos.
        mujoco.mj_forward(self.model, self.data)
