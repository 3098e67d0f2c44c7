"""A body's MuJoCo physics (dm_control's ``Physics`` idea): one model, one data, named queries, two modes.

:class:`BodyPhysics` loads the MJCF a :class:`~isac_arch.body.BodySpec` declares (``MjModel.from_xml_path``),
checks the declaration against it, and offers named queries in the body's own terms (the tool, its contact
with a surface, the wrist's wrench, a surface's frame) and a control interface with two modes:

* ``"position"``: joint servos (PD, written as affine position actuators evaluated by MuJoCo, their damping
  integrated implicitly by ``implicitfast``); gravity is cancelled by the bodies' ``gravcomp``;
* ``"teach"``: compliant; gravity compensated, no servo. The arm moves only because something pushes it
  (:meth:`BodyPhysics.apply_tool_wrench`, e.g. the teacher of :mod:`isac_arch.body.teaching`).

Every array returned is a copy: MuJoCo changes its buffers in place.
"""

from __future__ import annotations

import os
from typing import Literal

# headless: MuJoCo picks its OpenGL backend when first imported (an explicit MUJOCO_GL wins)
os.environ.setdefault("MUJOCO_GL", "osmesa")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import ArrayLike, NDArray  # noqa: E402

from .spec import BodyError, BodySpec  # noqa: E402

__all__ = ["BodyPhysics", "Mode", "HAND"]

_ERR_SHAPE = "{name} must have shape {expected}, got shape {got}; pass one value per joint ({joints})."
_ERR_MODE = "mode must be 'position' or 'teach', got {got!r}."
_ERR_STEPS = "n (number of physics steps) must be a positive integer, got {got!r}."
_ERR_JOINTS = "{path}: the body {name!r} declares joints {expected}, its MJCF has {got}; make them agree."
_ERR_NAME = "{path}: the body {name!r} declares {what} {item!r}, which its MJCF does not have."

Mode = Literal["position", "teach"]

#: the name of the hand that can hold the tool (a mocap body, its site and its weld, added at load)
HAND = "isac_hand"
#: the hand's weld: impedance (solimp's dmin = dmax) and time constant in physics steps (MuJoCo's stiffest is 2)
HAND_IMPEDANCE, HAND_TIMECONST_STEPS = 0.99, 2.0
#: the sensor of the tool's contacts with the default surface (added at load) and how many contacts it reports
TOOL_CONTACT, TOOL_CONTACT_SLOTS = "isac_tool_contact", 4
#: the sensor of the tool frame's position (world, added at load)
TOOL_POS = "isac_tool_pos"


def _with_hand(mjspec: "mujoco.MjSpec", spec: BodySpec, with_hand: bool = True) -> "mujoco.MjModel":
    """The body's model with a hand that can hold its tool (``with_hand``): a mocap body (a site, no geom: it
    touches nothing) welded to the tool site by an equality constraint, inactive until :meth:`BodyPhysics.hold_tool`;
    and the tool's sensors (its contacts with the default surface, its position). Added to the model at load; the
    body's MJCF is not changed. The hand costs every step about 4 % (one body more in MuJoCo's loops over bodies:
    3.78 against 3.93 us a step of the ISAC arm at home), the sensors nothing measurable."""
    if mjspec.site(spec.tool) is None:  # no tool to hold: the declaration's check names what is missing
        return mjspec.compile()
    if with_hand:
        _add_hand(mjspec, spec)
    _add_tool_sensors(mjspec, spec)
    return mjspec.compile()


def _add_hand(mjspec: "mujoco.MjSpec", spec: BodySpec) -> None:
    hand = mjspec.worldbody.add_body(name=HAND, mocap=True)
    hand.add_site(name=HAND, group=5, rgba=[0.0, 0.0, 0.0, 0.0])
    tc = HAND_TIMECONST_STEPS * mjspec.option.timestep
    mjspec.add_equality(name=HAND, type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_SITE, name1=HAND,
                        name2=spec.tool, active=False, solref=[tc, 1.0],
                        solimp=[HAND_IMPEDANCE, HAND_IMPEDANCE, 0.001, 0.5, 2.0])


def _add_tool_sensors(mjspec: "mujoco.MjSpec", spec: BodySpec) -> None:
    if spec.surfaces and mjspec.geom(spec.tool_geom) is not None and mjspec.geom(spec.surfaces[0].geom) is not None:
        # the tool's contacts with the default surface, as MuJoCo computes them in every step: how many, each one's
        # force in its frame (normal first) and distance, the closest first (tool_contact reads one slice of it)
        data = sum(1 << int(f) for f in (mujoco.mjtConDataField.mjCONDATA_FOUND, mujoco.mjtConDataField.mjCONDATA_FORCE,
                                         mujoco.mjtConDataField.mjCONDATA_DIST))
        mjspec.add_sensor(name=TOOL_CONTACT, type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=mujoco.mjtObj.mjOBJ_GEOM,
                          objname=spec.tool_geom, reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=spec.surfaces[0].geom,
                          intprm=[data, 1, TOOL_CONTACT_SLOTS])  # reduce 1: sorted by distance
    # and where the tool is (world), as the same step computes it (a session's record of a whole rollout reads it)
    mjspec.add_sensor(name=TOOL_POS, type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_SITE,
                      objname=spec.tool)


class BodyPhysics:
    """A body's simulation: MuJoCo model + data with named queries and two control modes.

    Parameters
    ----------
    spec : BodySpec
        The declaration; its ``mjcf`` is loaded.
    hand : bool, default True
        Add the hand that can hold the tool (:meth:`hold_tool`: the teacher's grip); without it a step is about
        4 % cheaper (a physics that never teaches).

    Attributes
    ----------
    spec : BodySpec
    model : mujoco.MjModel
        The model (constant apart from the servo gains this class sets).
    data : mujoco.MjData
        The state; read it through the named queries, which return copies.
    """

    def __init__(self, spec: BodySpec, *, hand: bool = True) -> None:
        self.spec = spec
        path = spec.mjcf
        try:
            self.model: mujoco.MjModel = _with_hand(mujoco.MjSpec.from_file(str(path)), spec, hand)
        except ValueError as exc:
            raise BodyError(f"body {spec.name!r}: MuJoCo cannot load {path}: {exc}") from None
        self.data: mujoco.MjData = mujoco.MjData(self.model)
        self._contact = self.data.contact  # MuJoCo's view of the contacts now (it follows ncon as it changes)
        m = self.model
        names = tuple(m.joint(i).name for i in range(m.njnt))
        if names != spec.joints:
            raise BodyError(_ERR_JOINTS.format(path=path, name=spec.name, expected=spec.joints, got=names))
        if m.nu != len(spec.joints):
            raise BodyError(f"{path}: the body {spec.name!r} needs one <general> actuator per joint "
                            f"({len(spec.joints)}), its MJCF has {m.nu}")

        def find(kind: str, what: str, item: str) -> int:
            try:
                return int(getattr(m, kind)(item).id)
            except KeyError:
                raise BodyError(_ERR_NAME.format(path=path, name=spec.name, what=what, item=item)) from None

        self._tool_site = find("site", "tool site", spec.tool)
        self._tool_xpos = self.data.site_xpos[self._tool_site]  # a view into MuJoCo's buffer (read per step)
        self._tool_geom = find("geom", "tool geom", spec.tool_geom)
        self._tool_body = find("body", "tool body", spec.tool_body)
        self._force_adr = int(m.sensor_adr[find("sensor", "force sensor", spec.force_sensor)])
        self._torque_adr = int(m.sensor_adr[find("sensor", "torque sensor", spec.torque_sensor)])
        self._surface_site = {s.name: find("site", "surface site", s.site) for s in spec.surfaces}
        self._surface_geom = {s.name: find("geom", "surface geom", s.geom) for s in spec.surfaces}
        for c in spec.cameras:
            find("camera", "camera", c)
        # the hand that can hold the tool (a mocap body welded to the tool frame; released unless held)
        try:
            self._hand_mocap: int | None = int(m.body_mocapid[m.body(HAND).id])
            self._hand_eq: int | None = int(m.equality(HAND).id)
        except KeyError:  # made without one (hand=False)
            self._hand_mocap = self._hand_eq = None
        try:
            self._tc_adr: int | None = int(m.sensor_adr[m.sensor(TOOL_CONTACT).id])
            self._tp_adr: int | None = int(m.sensor_adr[m.sensor(TOOL_POS).id])
        except KeyError:
            self._tc_adr = self._tp_adr = None
        self._link_ids = tuple(find("body", "link", b) for b in spec.links)
        self._allowed = {tuple(sorted((find("geom", "geom", a), find("geom", "geom", b))))
                         for a, b in spec.allowed_contacts}
        self.n_joints = len(spec.joints)
        self._contact_threshold = float(spec.contact_threshold_n)
        self.home = np.asarray(spec.home, float)
        self._kp = np.asarray(spec.kp, float)
        self._kd = np.asarray(spec.kd, float)
        # what set_joint_targets scales the velocity and torque feed-forward by, made once (every control step
        # of the actuator and the rehearsal sets targets)
        self._kd_over_kp = self._kd / np.maximum(self._kp, 1e-12)
        self._kp_safe = np.maximum(self._kp, 1e-12)
        self._zeros = np.zeros(self.n_joints)
        self._mode: Mode = "position"
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._wrench6 = np.zeros(6)
        self.reset()
        # the surfaces are static: their frames are computed once
        self._frames = {n: (self.data.site_xpos[i].copy(), self.data.site_xmat[i].reshape(3, 3).copy())
                        for n, i in self._surface_site.items()}
        # and the world-to-surface map in mm, scaled once (an ink recorder asks at every physics step)
        self._frames_mm = {n: (o, R * 1000.0) for n, (o, R) in self._frames.items()}
        self._default_surface = spec.surfaces[0].name
        o, R_mm = self._frames_mm[self._default_surface]
        self._xy_frame = (tuple(o.tolist()), tuple(R_mm[:, :2].ravel().tolist()))

    @classmethod
    def of(cls, body: BodySpec | str | None = None, *, hand: bool = True) -> "BodyPhysics":
        """The physics of ``body``: a :class:`BodySpec`, an installed body's name, or None (the default body);
        ``hand``: with the hand that can hold the tool (:meth:`hold_tool`; a physics that never teaches can do
        without it, about 4 % cheaper a step)."""
        if isinstance(body, BodySpec):
            return cls(body, hand=hand)
        from .spec import load_body

        return cls(load_body(body), hand=hand)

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
        """Joint angles, rad, shape (n_joints,) (copy)."""
        return self.data.qpos.copy()

    @property
    def qvel(self) -> NDArray[np.float64]:
        """Joint velocities, rad/s, shape (n_joints,) (copy)."""
        return self.data.qvel.copy()

    @property
    def joint_limits(self) -> NDArray[np.float64]:
        """Joint ranges, rad, array of shape (n_joints, 2): [lower, upper] per joint (copy)."""
        return self.model.jnt_range.copy()

    @property
    def mode(self) -> Mode:
        """Current control mode: ``"position"`` or ``"teach"``."""
        return self._mode

    def joint_vector(self, value: ArrayLike, name: str) -> NDArray[np.float64]:
        """``value`` as one float per joint (a scalar is repeated); a wrong shape is refused, naming the joints."""
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            arr = np.full(self.n_joints, float(arr))
        if arr.shape != (self.n_joints,):
            raise ValueError(_ERR_SHAPE.format(name=name, expected=(self.n_joints,), got=arr.shape,
                                               joints=", ".join(self.spec.joints)))
        return arr

    def reset(self, q: ArrayLike | None = None, *, keep_clock: bool = False) -> None:
        """Put the arm at rest at ``q`` (default the body's home), position mode holding ``q``; time 0 unless
        ``keep_clock`` (the simulation clock runs on: what was stamped with it stays in order).

        Parameters
        ----------
        q : array-like of shape (n_joints,), optional
            Joint angles, rad.
        keep_clock : bool, default False
        """
        q_arr = self.home if q is None else self.joint_vector(q, "q")
        t_keep = float(self.data.time)
        mujoco.mj_resetData(self.model, self.data)
        if keep_clock:
            self.data.time = t_keep
        self.data.qpos[:] = q_arr
        self.data.qvel[:] = 0.0
        self.set_mode("position")
        self.set_joint_targets(q_arr)
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ the tool
    def tool_position(self) -> NDArray[np.float64]:
        """The tool frame's origin in the world frame, m, shape (3,)."""
        return self.data.site_xpos[self._tool_site].copy()

    def tool_rotation(self) -> NDArray[np.float64]:
        """Orientation of the tool frame in the world, rotation matrix of shape (3, 3)."""
        return self.data.site_xmat[self._tool_site].reshape(3, 3).copy()

    def tool_velocity(self) -> NDArray[np.float64]:
        """Tool velocity in world axes, shape (6,): linear (m/s) then angular (rad/s)."""
        res = np.empty(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, self._tool_site, res, 0)
        return np.concatenate((res[3:], res[:3]))  # not np.r_: ten times the cost, and this is per step

    def tool_jacobian(self) -> NDArray[np.float64]:
        """MuJoCo's Jacobian of the tool site at the current state, shape (6, nv): linear rows, then angular."""
        mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self._tool_site)
        return np.vstack((self._jacp, self._jacr))

    def _tool_contacts(self, surface: str | None) -> list[int]:
        """Indices of the current contacts between the tool and the surface."""
        d = self.data
        if d.ncon == 0:  # the tool in the air: most steps of most motions
            return []
        tool = self._tool_geom
        geom = self._surface_geom[surface or self._default_surface]
        # the geom pairs of every contact in one read (an MjContact per index costs a microsecond each)
        return [i for i, (a, b) in enumerate(self._contact.geom.tolist())
                if (a == tool and b == geom) or (a == geom and b == tool)]

    def tool_contact(self, surface: str | None = None) -> tuple[bool, float]:
        """Whether the tool touches the surface (default: the first), and the normal force, N.

        Returns
        -------
        touching : bool
            Normal force above the body's ``contact_threshold_n``.
        force : float
            Sum of the normal forces of the tool/surface contacts, N.
        """
        if self._tc_adr is not None and (surface is None or surface == self._default_surface):
            a = self._tc_adr
            n = int(self.data.sensordata[a])
            if n == 0:
                return False, 0.0
            if n <= TOOL_CONTACT_SLOTS:  # every one in the sensor (the closest first): their normal forces
                v = self.data.sensordata[a: a + 5 * n].tolist()
                total = sum(v[1::5])
                return total > self._contact_threshold, total
        total = 0.0
        for i in self._tool_contacts(surface):
            mujoco.mj_contactForce(self.model, self.data, i, self._wrench6)
            total += self._wrench6[0].item()
        return total > self._contact_threshold, total

    def tool_in_surface(self, surface: str | None = None) -> bool:
        """Whether the tool is in the surface (a tool/surface contact with penetration), whatever the force.

        MuJoCo's soft contact can report no normal force for one step while the tool stays 0.2 mm deep, where
        the friction turns at a sharp reversal of a stroke: judged by the force alone the contact broke there."""
        if self._tc_adr is not None and (surface is None or surface == self._default_surface):
            sd, a = self.data.sensordata, self._tc_adr
            return bool(sd[a] > 0.0 and sd[a + 4] < 0.0)  # the closest contact in the surface
        idx = self._tool_contacts(surface)
        if not idx:
            return False
        dist = self._contact.dist
        return any(dist[i] < 0.0 for i in idx)

    def tool_touches(self) -> bool:
        """Whether the tool touches the default surface: ``tool_contact()[0] or tool_in_surface()``, in one read."""
        a = self._tc_adr
        if a is None:
            return self.tool_contact()[0] or self.tool_in_surface()
        sd = self.data.sensordata
        n = int(sd[a])
        if n == 0:
            return False
        if n > TOOL_CONTACT_SLOTS:
            return self.tool_contact()[0] or self.tool_in_surface()
        v = sd[a: a + 5 * n].tolist()
        return v[4] < 0.0 or sum(v[1::5]) > self._contact_threshold

    def tool_contacts_of(self, sensordata: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        """:meth:`tool_contact` and :meth:`tool_in_surface` (default surface) of many states at once, from their
        sensor readings (rows of ``sensordata``, as ``mujoco.rollout`` returns them): touching (N,), force (N,) N, in
        the surface (N,). Where more contacts than the sensor's slots touch (never a tool tip on a flat surface),
        the force is that of the closest ones."""
        if self._tc_adr is None:
            raise ValueError(f"body {self.spec.name!r}: no tool contact sensor (its tool geom or surface is missing)")
        a, n = self._tc_adr, TOOL_CONTACT_SLOTS
        block = sensordata[:, a: a + 5 * n].reshape(len(sensordata), n, 5)
        found = block[:, 0, 0]
        force = block[:, :, 1].sum(axis=1)
        inside = (found > 0.0) & (block[:, 0, 4] < 0.0)
        return force > self._contact_threshold, force, inside

    def tool_positions_of(self, sensordata: NDArray[np.float64]) -> NDArray[np.float64]:
        """The tool frame's origin (world, m) of many states at once, from their sensor readings: (N, 3)."""
        if self._tp_adr is None:
            raise ValueError(f"body {self.spec.name!r}: no tool position sensor")
        return sensordata[:, self._tp_adr: self._tp_adr + 3]

    def tool_xy_on_surface(self) -> tuple[float, float]:
        """The tool's x, y on the default surface, mm (:meth:`tool_on_surface`'s first two, as Python floats)."""
        x0, x1, x2 = self._tool_xpos.tolist()
        (o0, o1, o2), (r00, r01, r10, r11, r20, r21) = self._xy_frame
        d0, d1, d2 = x0 - o0, x1 - o1, x2 - o2
        return d0 * r00 + d1 * r10 + d2 * r20, d0 * r01 + d1 * r11 + d2 * r21

    def wrench(self) -> NDArray[np.float64]:
        """The wrist's force-torque sensor, shape (6,): force (N) then torque (N m), in its site's frame."""
        d = self.data.sensordata
        # not np.r_ (ten times the cost): the actuator and the rehearsal read it every control step
        return np.concatenate((d[self._force_adr: self._force_adr + 3], d[self._torque_adr: self._torque_adr + 3]))

    # ------------------------------------------------------------------ surfaces
    def surface_placement(self, surface: str | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``oMsurface``: the surface frame in the world, origin (3,) m and rotation (3, 3) (columns: its axes)."""
        o, R = self._frames[surface or self._default_surface]
        return o.copy(), R.copy()

    def world_to_surface(self, p_world: ArrayLike, surface: str | None = None) -> NDArray[np.float64]:
        """World points (..., 3) in m to surface coordinates (..., 3) in mm (z = height above it)."""
        o, R_mm = self._frames_mm[surface or self._default_surface]
        return (np.asarray(p_world, dtype=float) - o) @ R_mm

    def surface_to_world(self, xyz_mm: ArrayLike, surface: str | None = None) -> NDArray[np.float64]:
        """Surface coordinates (..., 3) in mm to world points (..., 3) in m."""
        o, R = self._frames[surface or self._default_surface]
        return o + (np.asarray(xyz_mm, dtype=float) / 1000.0) @ R.T

    def tool_on_surface(self, surface: str | None = None) -> NDArray[np.float64]:
        """The tool in the surface frame, mm, shape (3,): x, y along it, z above it."""
        o, R_mm = self._frames_mm[surface or self._default_surface]
        return (self._tool_xpos - o) @ R_mm

    # ------------------------------------------------------------------ collisions
    def collisions(self) -> list[tuple[str, str]]:
        """Geom pairs in contact now where one is the arm's and the contact is not declared work.

        Only what the MJCF lets collide is seen: :meth:`collide_everything` (a private copy, for a rehearsal)
        makes every geom collide."""
        m, d = self.model, self.data
        out = []
        for i in range(d.ncon):
            g1, g2 = int(d.contact[i].geom1), int(d.contact[i].geom2)
            if (m.geom_bodyid[g1] not in self._link_ids and m.geom_bodyid[g2] not in self._link_ids) or \
                    (min(g1, g2), max(g1, g2)) in self._allowed:
                continue
            out.append((m.geom(g1).name, m.geom(g2).name))
        return out

    def collide_everything(self) -> None:
        """Make every geom collide with every other (in a private copy: the rehearsal's collision check)."""
        self.model.geom_contype[:] = 1
        self.model.geom_conaffinity[:] = 1

    def is_link_geom(self, name: str) -> bool:
        """Whether geom ``name`` belongs to one of the arm's links."""
        return int(self.model.geom_bodyid[self.model.geom(name).id]) in self._link_ids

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
        kp = self._kp if on else self._zeros
        kd = self._kd if on else self._zeros
        # affine actuator: force = kp * ctrl - kp * q - kd * qdot
        m.actuator_gainprm[:, 0] = kp
        m.actuator_biasprm[:, 0] = 0.0
        m.actuator_biasprm[:, 1] = -kp
        m.actuator_biasprm[:, 2] = -kd

    def set_joint_targets(self, q: ArrayLike, qd: ArrayLike | None = None, tau: ArrayLike | None = None) -> None:
        """Joint setpoints for position mode (the command interfaces: position, velocity, torque feed-forward).

        Parameters
        ----------
        q : array-like of shape (n_joints,)
            Target joint angles, rad.
        qd : array-like of shape (n_joints,), optional
            Target joint velocities, rad/s (velocity feed-forward: torque
            ``kp (q - q_meas) + kd (qd - qd_meas)``).
        tau : array-like of shape (n_joints,), optional
            Torque feed-forward, N m, added to the PD law (e.g. inverse dynamics of the planned motion).
        """
        ctrl = self.joint_vector(q, "q")
        if qd is not None:
            ctrl = ctrl + self._kd_over_kp * self.joint_vector(qd, "qd")
        if tau is not None:
            # the affine servo's force is kp (ctrl - q) - kd qdot: an offset of tau / kp adds tau
            ctrl = ctrl + self.joint_vector(tau, "tau") / self._kp_safe
        self.data.ctrl[:] = ctrl

    def apply_tool_wrench(self, force: ArrayLike, torque: ArrayLike | None = None) -> None:
        """Push the arm with a wrench acting AT THE TOOL FRAME (world axes), held until changed.

        Written into ``xfrc_applied`` of the tool's body (which MuJoCo applies at the body's centre of mass),
        so the wrist force-torque sensor feels it.

        Parameters
        ----------
        force : array-like of shape (3,)
            Force at the tool, N, world axes.
        torque : array-like of shape (3,), optional
            Torque, N m, world axes.
        """
        f0, f1, f2 = (float(x) for x in force)
        a0, a1, a2 = (self.data.site_xpos[self._tool_site] - self.data.xipos[self._tool_body]).tolist()
        xf = self.data.xfrc_applied[self._tool_body]
        xf[:3] = (f0, f1, f2)
        # moment of the tool force about the centre of mass (a x f, written out: np.cross is slow)
        xf[3:] = (a1 * f2 - a2 * f1, a2 * f0 - a0 * f2, a0 * f1 - a1 * f0)
        if torque is not None:
            xf[3:] += np.asarray(torque, dtype=float)

    def clear_applied(self) -> None:
        """Remove every external force (a teacher's wrench, a hand holding the tool)."""
        self.data.xfrc_applied[:] = 0.0
        self.data.qfrc_applied[:] = 0.0
        if self._hand_eq is not None:
            self.data.eq_active[self._hand_eq] = 0

    # ------------------------------------------------------------------ a hand holding the tool
    def hold_tool(self, rotation: ArrayLike | None = None) -> None:
        """A hand takes the tool where it is (orientation ``rotation``, default the tool's now) and holds it there
        until :meth:`move_hand` moves it or :meth:`clear_applied` lets go.

        The hand is a mocap body welded to the tool frame by a soft equality constraint (solref: time constant
        :attr:`hand_timeconst`, critically damped); the constraint's force acts on the tool's body, so the
        wrist's force-torque sensor feels the hand. The arm keeps its mode (teach mode: only the hand moves it).
        """
        if self._hand_eq is None:
            raise ValueError(f"this physics of body {self.spec.name!r} was made without a hand (hand=False)")
        d = self.data
        R = self.tool_rotation() if rotation is None else np.asarray(rotation, dtype=float).reshape(3, 3)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, R.ravel())
        d.mocap_pos[self._hand_mocap] = d.site_xpos[self._tool_site]
        d.mocap_quat[self._hand_mocap] = quat
        d.eq_active[self._hand_eq] = 1

    def move_hand(self, position: ArrayLike) -> None:
        """Move the hand holding the tool (:meth:`hold_tool`) to ``position`` (world, m), orientation kept."""
        self.data.mocap_pos[self._hand_mocap] = position

    @property
    def has_hand(self) -> bool:
        """Whether this physics has the hand that can hold the tool (made with ``hand=True``)."""
        return self._hand_eq is not None

    @property
    def holding(self) -> bool:
        """Whether the hand holds the tool."""
        return self._hand_eq is not None and bool(self.data.eq_active[self._hand_eq])

    @property
    def hand_timeconst(self) -> float:
        """The hand's weld: its time constant, s (its damping ratio is 1, its impedance :data:`HAND_IMPEDANCE`)."""
        return float(self.model.eq_solref[self._hand_eq, 0])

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
