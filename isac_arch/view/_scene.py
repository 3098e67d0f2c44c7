"""What the view shows, logged to Rerun from blackboard messages: the same for a live group and a recording.

:class:`BodyScene` is the body as MuJoCo has it (each geom a Rerun primitive; the moving ones one entity whose
poses in the world come from forward kinematics of the joint angles); :class:`ViewFeed` takes ``(key,
envelope, payload)`` one at a time (:meth:`ViewFeed.take`) and logs what each says on the ``time`` timeline
(the sender's wall clock, so that a recording scrubs as it was lived).

Entities: ``world/...`` the arm, the work surface, the marks laid on it and the plan's tool path in 3-D;
``surface/<layer>/...`` each layer of marks flat (surface mm, y up the surface drawn up); ``joints`` the
joint angles, ``tracking`` the joint tracking error (mrad) and the contact force (N), ``latent/<name>`` the
motion model's latent trajectories of the plans (``plan/latent``); ``status/agents``,
``status/topics`` and ``log/...`` the agents, the blackboard's rates, the commands, answers and errors.
"""

from __future__ import annotations

import time
from collections import defaultdict
from typing import Any

import numpy as np

__all__ = ["BodyScene", "ViewFeed", "blueprint", "ARM_HZ", "SERIES_HZ", "LIVE_SERIES_WINDOW_S", "TRACKING_SERIES"]

#: the most arm poses a second logged (the simulator's 500 Hz decimated on the sender's clock): what the viewer
#: takes in a frame is bounded (~10 ms of it), and with 30 poses and 50 samples a second a browser drawing one
#: frame a second fell behind the arm (19 -> 26 s); with 15 and 20 it caught up (40 -> 18 s; docs/view.md)
ARM_HZ = 15.0
#: the series of the ``tracking`` entity, in the order its scalars are logged
TRACKING_SERIES = ["joint error (mrad)", "contact force (N)"]
#: the most samples a second of each time series (see :data:`ARM_HZ`)
SERIES_HZ = 20.0
#: the live view's time series show this many seconds before the time cursor (a plot of the whole session
#: costs the browser more each frame as the session grows)
LIVE_SERIES_WINDOW_S = 20.0
#: how often the table of topics' rates is rewritten, s of the senders' clock
RATES_EVERY_S = 2.0
#: a pose or sample that has not changed is logged again only after this long, s (an arm at rest costs the
#: browser nothing)
UNCHANGED_EVERY_S = 2.0
#: joint angles closer than this to the last logged ones are "unchanged", rad
SAME_Q_RAD = 1e-5
#: a setpoint older than this (s) is not compared with the joint angles
SETPOINT_FRESH_S = 0.2
#: how far above the surface the marks are drawn in 3-D, m (so that they are not inside its box)
MARKS_LIFT_M = 0.0008

_GEOM_COLOUR = (150, 150, 160, 255)
_MARK_COLOURS = [(20, 30, 120, 255), (150, 40, 30, 255), (20, 110, 40, 255), (120, 60, 140, 255)]
_PLAN_TOUCH = (40, 150, 255, 255)
_PLAN_AIR = (120, 200, 255, 120)


def _posed(cls_name: str) -> Any:
    def make(**kw: Any) -> Any:
        import rerun as rr

        return getattr(rr, cls_name).from_fields(**kw)
    return make


#: MuJoCo's primitive geom types, by the batch of ``world/arm`` that draws them when they move
_KIND = {4: "ellipsoids", 2: "ellipsoids", 3: "capsules", 5: "cylinders", 6: "boxes"}  # mjtGeom values
_KIND_POSED = {"ellipsoids": _posed("Ellipsoids3D"), "cylinders": _posed("Cylinders3D"), "boxes": _posed("Boxes3D")}


def _rgba(rgba: np.ndarray) -> tuple[int, int, int, int]:
    return tuple(int(round(255 * float(v))) for v in rgba)  # type: ignore[return-value]


class BodyScene:
    """The body's geometry and forward kinematics, in MuJoCo's own model of it (the view's private copy).

    The fixed geoms are logged once, each an entity under ``world/fixed``. The moving ones (a joint anywhere up
    their body's tree) are one entity, ``world/arm``: one batch of primitives per kind whose sizes and colours are
    logged once and whose poses in the world (and the tool's tip) are logged together at each pose
    (:meth:`log_pose`). The viewer takes in a stream one chunk per entity and hand-over, and a software renderer
    on a loaded machine takes ~10 chunks a second: one entity for the moving arm, not one per link. (A moving
    mesh geom is not drawn: the bodies drawn so far have none.)
    """

    #: the entity of the moving geoms and the tool's tip
    ARM = "world/arm"

    def __init__(self, body: Any):
        import mujoco

        from ..body.physics import BodyPhysics

        self.spec = body
        self.physics = BodyPhysics(body, hand=False)
        self.mujoco = mujoco
        m = self.physics.model
        self.model, self.data = m, self.physics.data
        self.joint_names = list(body.joints)
        self._moving_bodies = {i for i in range(1, m.nbody) if self._moves(i)}
        # the visible moving geoms, by the Rerun kind that draws them (Capsules3D, ...)
        self._moving: dict[str, list[int]] = defaultdict(list)
        for g in self._visible_geoms():
            if int(m.geom_bodyid[g]) in self._moving_bodies:
                kind = _KIND.get(int(m.geom_type[g]))
                if kind is not None:
                    self._moving[kind].append(g)
        surface = body.surface()
        self.surface_size_mm = tuple(float(v) for v in surface.size_mm)
        self.surface_origin, self.surface_rotation = self.physics.surface_placement()

    def _moves(self, i: int) -> bool:
        m = self.model
        while i > 0:
            if m.body_jntnum[i] > 0:
                return True
            i = int(m.body_parentid[i])
        return False

    def _visible_geoms(self) -> list[int]:
        m = self.model
        out = []
        for g in range(m.ngeom):
            rgba = self._colour(g)
            if rgba[3] > 0 and m.geom_group[g] < 3 and np.any(m.geom_size[g] > 0):
                out.append(g)
        return out

    def _colour(self, g: int) -> tuple[int, int, int, int]:
        m = self.model
        return _rgba(m.mat_rgba[m.geom_matid[g]] if m.geom_matid[g] >= 0 else m.geom_rgba[g])

    def log_static(self, rec: Any) -> None:
        """Every visible geom, once: a fixed one at its pose in the world, a moving one's size and colour in
        :attr:`ARM`'s batches (their poses come with each :meth:`log_pose`)."""
        import rerun as rr

        m, mj = self.model, self.mujoco
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        mj.mj_forward(m, self.data)
        for g in self._visible_geoms():
            if int(m.geom_bodyid[g]) in self._moving_bodies:
                continue
            path = f"world/fixed/{m.geom(g).name or f'geom{g}'}"
            quat = np.zeros(4)
            mj.mju_mat2Quat(quat, self.data.geom_xmat[g])
            rec.log(path, rr.Transform3D(translation=self.data.geom_xpos[g].tolist(),
                                         quaternion=rr.Quaternion(xyzw=[*quat[1:].tolist(), float(quat[0])])),
                    static=True)
            shape = self._primitive(int(m.geom_type[g]), m.geom_size[g], self._colour(g), g)
            if shape is not None:
                rec.log(path, shape, static=True)
        shapes = [self._moving_shapes(kind, gs) for kind, gs in self._moving.items()]
        shapes.append(rr.Points3D.from_fields(radii=[0.004], colors=[(255, 120, 0, 255)]))  # the tool's tip
        rec.log(self.ARM, *shapes, static=True)
        self.log_surface_frame(rec)

    def _moving_shapes(self, kind: str, gs: list[int]) -> Any:
        """The sizes and colours of the moving geoms ``gs``, of one Rerun ``kind``."""
        import rerun as rr

        m = self.model
        size = m.geom_size[gs]
        colours = [self._colour(g) for g in gs]
        if kind == "capsules":
            return rr.Capsules3D.from_fields(lengths=2 * size[:, 1], radii=size[:, 0], colors=colours)
        if kind == "cylinders":
            return rr.Cylinders3D.from_fields(lengths=2 * size[:, 1], radii=size[:, 0], colors=colours,
                                              fill_mode="solid")
        if kind == "boxes":
            return rr.Boxes3D.from_fields(half_sizes=size, colors=colours, fill_mode="solid")
        half = np.array([[v[0]] * 3 if int(m.geom_type[g]) == self.mujoco.mjtGeom.mjGEOM_SPHERE else v
                         for g, v in zip(gs, size)])
        return rr.Ellipsoids3D.from_fields(half_sizes=half, colors=colours, fill_mode="solid")

    def _primitive(self, kind: int, size: np.ndarray, colour: tuple[int, ...], g: int) -> Any:
        import rerun as rr

        T = self.mujoco.mjtGeom
        if kind == T.mjGEOM_PLANE:
            return rr.Boxes3D(half_sizes=[[float(size[0]), float(size[1]), 0.0005]], colors=[(210, 210, 215, 255)],
                              fill_mode="solid")
        if kind == T.mjGEOM_BOX:
            return rr.Boxes3D(half_sizes=[size.tolist()], colors=[colour], fill_mode="solid")
        if kind == T.mjGEOM_SPHERE:
            return rr.Ellipsoids3D(radii=[float(size[0])], colors=[colour], fill_mode="solid")
        if kind == T.mjGEOM_ELLIPSOID:
            return rr.Ellipsoids3D(half_sizes=[size.tolist()], colors=[colour], fill_mode="solid")
        if kind == T.mjGEOM_CAPSULE:  # MuJoCo's is centred on its body's origin; Rerun's starts there
            return rr.Capsules3D(lengths=[2 * float(size[1])], radii=[float(size[0])],
                                 translations=[[0.0, 0.0, -float(size[1])]], colors=[colour])
        if kind == T.mjGEOM_CYLINDER:
            return rr.Cylinders3D(lengths=[2 * float(size[1])], radii=[float(size[0])], colors=[colour],
                                  fill_mode="solid")
        if kind == T.mjGEOM_MESH:
            m = self.model
            k = int(m.geom_dataid[g])
            v0, nv = int(m.mesh_vertadr[k]), int(m.mesh_vertnum[k])
            f0, nf = int(m.mesh_faceadr[k]), int(m.mesh_facenum[k])
            return rr.Mesh3D(vertex_positions=m.mesh_vert[v0:v0 + nv], triangle_indices=m.mesh_face[f0:f0 + nf],
                             albedo_factor=colour)
        return None

    def log_pose(self, rec: Any, q: list[float]) -> None:
        """The moving geoms' poses in the world and the tool's tip at joint angles ``q``: one row of
        :attr:`ARM`."""
        import rerun as rr

        d = self.data
        d.qpos[: len(q)] = q
        self.mujoco.mj_kinematics(self.model, d)
        rows = []
        for kind, gs in self._moving.items():
            pos = d.geom_xpos[gs]
            mats = d.geom_xmat[gs].reshape(-1, 3, 3)
            quats = np.zeros((len(gs), 4))  # MuJoCo's wxyz, then Rerun's xyzw
            for i, g in enumerate(gs):
                self.mujoco.mju_mat2Quat(quats[i], d.geom_xmat[g])
            quats = quats[:, [1, 2, 3, 0]]
            if kind == "capsules":  # Rerun's capsule starts at its translation: MuJoCo's is centred
                start = pos - mats[:, :, 2] * self.model.geom_size[gs][:, 1:2]
                rows.append(rr.Capsules3D.from_fields(translations=start, quaternions=quats))
            else:
                rows.append(_KIND_POSED[kind](centers=pos, quaternions=quats))
        rows.append(rr.Points3D.from_fields(positions=[d.site_xpos[self.physics._tool_site].tolist()]))
        rec.log(self.ARM, *rows)

    def log_surface_frame(self, rec: Any) -> None:
        """The work surface's outline in its flat views (surface mm, drawn with y up)."""
        import rerun as rr

        W, H = self.surface_size_mm
        rec.log("surface", rr.LineStrips2D([[[0, 0], [W, 0], [W, H], [0, H], [0, 0]]], colors=[(90, 90, 90, 255)],
                                           radii=[0.4]), static=True)

    def to_world(self, pts_mm: np.ndarray) -> np.ndarray:
        """Surface mm (n, 2) to world m (n, 3), lifted by :data:`MARKS_LIFT_M`."""
        pts = np.c_[pts_mm, np.full(len(pts_mm), 1e3 * MARKS_LIFT_M)]
        return self.physics.surface_to_world(pts)

    def to_surface(self, pts_world: np.ndarray) -> np.ndarray:
        """World m (n, 3) to surface mm (n, 2)."""
        return np.asarray(self.physics.world_to_surface(pts_world))[:, :2]

    def flat(self, pts_mm: np.ndarray) -> np.ndarray:
        """Surface mm (y up) to the flat view's (y down, as Rerun draws 2-D)."""
        return np.c_[pts_mm[:, 0], self.surface_size_mm[1] - pts_mm[:, 1]]


class ViewFeed:
    """Blackboard messages to Rerun logs; one per view, fed from one thread."""

    def __init__(self, rec: Any, scene: BodyScene, *, robot: str):
        self.rec, self.scene, self.robot = rec, scene, robot
        self.prefix = f"isac/{robot}/"
        self._next_arm = 0.0
        self._last_q: np.ndarray | None = None
        self._last_q_t = 0.0
        self._next_series: dict[str, float] = defaultdict(float)
        self._setpoint: tuple[float, np.ndarray] | None = None
        self._force = float("nan")  # the latest contact force, N
        # latent trajectories of the plans handed over, not yet logged: (entity, times s since the epoch, z)
        self._latent: list[tuple[str, np.ndarray, np.ndarray]] = []
        self._latent_named: set[str] = set()
        # marks: (observer, layer) -> generation, runs (lists of points mm)
        self._marks: dict[tuple[str, str], tuple[int, list[list[list[float]]]]] = {}
        self.layers: list[str] = []
        self.agents: dict[str, dict[str, Any]] = {}
        self.executive: dict[str, Any] = {}
        self._counts: dict[str, int] = defaultdict(int)
        self._rates: dict[str, float] = {}
        self._totals: dict[str, int] = defaultdict(int)
        self._window0: float | None = None
        self.on_new_layer: Any = None  # called with the layers' names when a new one appears (a new blueprint)
        #: called with a function that logs something static (the view keeps such logs apart from the data's:
        #: :class:`isac_arch.view._gate.RrdStream`'s head); by default the function is just called
        self.around_static: Any = lambda log: log()
        self.last_t: float | None = None  # the data time of the last message taken (the sender's clock)
        self._last_plan: Any = None
        self._topics_doc: str | None = None
        #: wall-clock time each Marks message was logged, by its t_seen (the bench's)
        self.marks_logged: list[tuple[float, float]] = []

    # -- the one entry --------------------------------------------------------------------------------
    def take(self, key: str, env: Any, payload: Any) -> None:
        """Log what one message says (``env`` its envelope, ``payload`` its decoded payload)."""
        import rerun as rr

        rec = self.rec
        t = float(env.t)
        rec.set_time("time", timestamp=t)
        self.last_t = t
        rel = key[len(self.prefix):] if key.startswith(self.prefix) else key
        self._count(rel, t)
        kind = env.kind
        if kind == "joint_state" and rel == "sensor/joint_state":
            self._joints(t, payload)
            self._latent_until(t)
        elif kind == "setpoint":
            self._setpoint = (t, np.asarray(payload.q, float))
        elif kind == "force" and rel == "sensor/force":
            self._force = float(payload.contact_force)  # logged with the next joint angles
        elif kind == "marks":
            self._marks_of(payload)
        elif kind == "plan_path":
            self._plan(payload)
        elif kind == "plan_latent":
            self._latent_of(t, payload)
        elif kind == "executive_state":
            self.executive = payload.model_dump()
            self._agent_doing("executive", payload.state + (f" ({payload.command})" if payload.command and
                                                             payload.state != "idle" else ""))
            rec.log("log/executive", rr.TextLog(f"{payload.state}: {payload.command or ''}", level="INFO"))
        elif kind in ("text_command", "spoken_command"):
            rec.log("log/commands", rr.TextLog(f"said: {payload.text}", level="INFO"))
        elif kind == "event":
            self._event(payload, env.source)
        elif kind == "error":
            rec.log("log/errors", rr.TextLog(f"{env.source}: {payload.code}: {payload.message}"[:400],
                                             level="WARN"))
        self._seen(env.source, t)

    # -- the arm ---------------------------------------------------------------------------------------
    def _joints(self, t: float, js: Any) -> None:
        import rerun as rr

        q = list(js.q)
        qa = np.asarray(q)
        same = (self._last_q is not None and len(self._last_q) == len(qa)
                and float(np.abs(self._last_q - qa).max()) < SAME_Q_RAD and t - self._last_q_t < UNCHANGED_EVERY_S)
        if same:
            return  # the arm rests: nothing new to draw
        self._last_q, self._last_q_t = qa, t
        if t >= self._next_arm:
            self._next_arm = t + 1.0 / ARM_HZ
            self.scene.log_pose(self.rec, q)
        if t >= self._next_series["joints"]:
            self._next_series["joints"] = t + 1.0 / SERIES_HZ
            self.rec.log("joints", rr.Scalars(q))
            sp = self._setpoint
            err = float("nan")  # no setpoint to compare with: a gap in the plot
            if sp is not None and t - sp[0] <= SETPOINT_FRESH_S and len(sp[1]) == len(q):
                err = 1e3 * float(np.abs(sp[1] - np.asarray(q)).max())
            # one entity, two series: one chunk per hand-over, not two
            self.rec.log("tracking", rr.Scalars([err, self._force]))

    # -- the work: marks and the plan ------------------------------------------------------------------
    def _marks_of(self, m: Any) -> None:
        """Log the runs ``m`` adds to or extends, each run its own entity (``.../marks/<index>``, in the flat view
        and in 3-D): a message costs the viewer only what is new in it, not the whole layer again. A new
        generation (a clear: a new sheet) clears the layer's entities first."""
        import rerun as rr

        k = (m.observer, m.layer)
        gen, runs = self._marks.get(k, (-1, []))
        flat_root, world_root = f"surface/{m.layer}/marks", f"world/marks/{m.observer}/{m.layer}"
        if gen != m.generation:
            if gen >= 0:
                self.rec.log(flat_root, rr.Clear(recursive=True))
                self.rec.log(world_root, rr.Clear(recursive=True))
            gen, runs = m.generation, []
        if m.layer not in self.layers:
            self.layers.append(m.layer)
            if self.on_new_layer is not None:
                self.on_new_layer(list(self.layers))
        touched = []
        for run in m.runs:
            while len(runs) <= run.index:
                runs.append([])
            pts = runs[run.index]
            del pts[run.start:]
            pts.extend(run.points)
            touched.append(run.index)
        self._marks[k] = (gen, runs)
        self._log_runs(k, sorted(set(touched)))
        self.marks_logged.append((float(m.t_seen), time.time()))

    def _log_runs(self, k: tuple[str, str], which: list[int]) -> None:
        """Log the runs ``which`` of the layer ``k`` (observer, layer) as they are now, flat and in 3-D."""
        import rerun as rr

        observer, layer = k
        _gen, runs = self._marks[k]
        colour = _MARK_COLOURS[self.layers.index(layer) % len(_MARK_COLOURS)]
        for i in which:
            if not runs[i]:
                continue
            s = np.asarray(runs[i], float)
            s = np.vstack([s, s]) if len(s) == 1 else s
            self.rec.log(f"surface/{layer}/marks/{i}", rr.LineStrips2D([self.scene.flat(s)], colors=[colour],
                                                                        radii=[0.6]))
            self.rec.log(f"world/marks/{observer}/{layer}/{i}", rr.LineStrips3D([self.scene.to_world(s)],
                                                                                 colors=[colour], radii=[0.0006]))

    def _plan(self, p: Any) -> None:
        import rerun as rr

        if self._draw_plan(p):
            self._last_plan = p
            self.rec.log("log/commands", rr.TextLog(f"plan {p.id}: {p.words} "
                                                    f"({len(np.asarray(p.tip).reshape(-1, 3))} points)",
                                                    level="DEBUG"))

    def _draw_plan(self, p: Any) -> bool:
        """Draw the plan's tool path, in 3-D and flat; False for a plan with no path."""
        import rerun as rr

        tip = np.asarray(p.tip, float).reshape(-1, 3)
        touch = np.asarray(p.contact, bool)
        if not len(tip):
            return False
        # the path cut where the tool lands and lifts: each piece coloured by whether it touches
        cuts = np.flatnonzero(np.diff(touch.astype(np.int8))) + 1
        pieces = [(a, b) for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(tip)])]
        strips = [tip[a:min(b + 1, len(tip))] for a, b in pieces]
        colours = [_PLAN_TOUCH if touch[a] else _PLAN_AIR for a, _ in pieces]
        self.rec.log("world/plan", rr.LineStrips3D(strips, colors=colours, radii=[0.0005]))
        flat = [self.scene.flat(self.scene.to_surface(s)) for s, (a, _) in zip(strips, pieces) if touch[a]]
        self.rec.log("surface/plan", rr.LineStrips2D(flat, colors=[(40, 150, 255, 160)], radii=[0.35]))
        return True

    def _latent_of(self, t: float, p: Any) -> None:
        """A plan's latent trajectories, each on ``latent/<name>``: kept, and logged sample by sample as the arm's
        joint angles reach their times (:meth:`_latent_until`), on the timeline from the plan's hand-over ``t``
        (the routine loop starts it then): no data in the view's future, which its cursor would follow."""
        import rerun as rr

        for tr in p.tracks:
            path = f"latent/{tr.name}"
            z = np.asarray(tr.z, float)
            if path not in self._latent_named:
                self._latent_named.add(path)
                names = [f"{tr.name}: z{j + 1}" for j in range(z.shape[1])]
                self.around_static(lambda: self.rec.log(path, rr.SeriesLines(names=names), static=True))
            ts = t + np.asarray(tr.t, float)
            # a gap after the track's end: the next plan's track is not joined to it by a line
            self._latent.append((path, np.r_[ts, ts[-1] + 1e-3], np.vstack([z, np.full((1, z.shape[1]), np.nan)])))
        self._latent_until(t)

    def _latent_until(self, t: float) -> None:
        """Log the kept latent samples whose time has come (``t``, the sender's clock)."""
        import rerun as rr

        left = []
        for path, ts, z in self._latent:
            n = int(np.searchsorted(ts, t, side="right"))
            if n:
                self.rec.send_columns(path, indexes=[rr.TimeColumn("time", timestamp=ts[:n])],
                                      columns=rr.Scalars.columns(scalars=z[:n]))
            if n < len(ts):
                left.append((path, ts[n:], z[n:]))
        self._latent = left

    # -- the group ------------------------------------------------------------------------------------
    def _event(self, e: Any, source: str) -> None:
        import rerun as rr

        d = e.data or {}
        if e.name == "response":
            self.rec.log("log/commands", rr.TextLog(f"answer ({'ok' if d.get('ok') else 'NOT ok'}): "
                                                    f"{d.get('text', '')}"[:400],
                                                    level="INFO" if d.get("ok") else "WARN"))
        elif e.name == "agent_exited":
            name = str(d.get("agent") or d.get("name") or "?")
            a = self.agents.setdefault(name, {"name": name})
            a.update(alive=False, doing=f"exited (code {d.get('exit_code')})")
            self.log_agents()
        elif e.name in ("estop", "teach_started", "teach_finished", "model_learned", "label_needed", "arm_held"):
            self.rec.log("log/events", rr.TextLog(f"{e.name} from {source}: "
                                                  + ", ".join(f"{k}={v}" for k, v in list(d.items())[:5])[:300],
                                                  level="WARN" if e.name == "estop" else "INFO"))

    def set_agents(self, agents: list[dict[str, Any]]) -> None:
        """The group's agents as the supervisor lists them (``group.query ps``)."""
        for a in agents:
            row = self.agents.setdefault(a["name"], {"name": a["name"]})
            row.update(alive=bool(a.get("alive")), restarts=a.get("restarts", 0), pid=a.get("pid"),
                       state=a.get("state"))
        self.log_agents()

    def set_alive(self, name: str, alive: bool) -> None:
        row = self.agents.setdefault(name, {"name": name})
        if row.get("alive") != alive:
            row["alive"] = alive
            self.log_agents()

    def _agent_doing(self, name: str, doing: str) -> None:
        self.agents.setdefault(name, {"name": name})["doing"] = doing
        self.log_agents()

    def _seen(self, source: str, t: float) -> None:
        row = self.agents.get(source)
        if row is None and (source in ("test", "supervisor") or source.startswith("cli")):
            return
        if row is None:  # a recording lists the agents that said something
            self.agents[source] = row = {"name": source, "alive": None}
            self.log_agents()
        row["last_said"] = t

    def log_agents(self) -> None:
        import rerun as rr

        lines = ["| agent | alive | state | restarts | pid | doing |", "| --- | --- | --- | --- | --- | --- |"]
        for name in sorted(self.agents):
            a = self.agents[name]
            alive = {True: "yes", False: "**no**", None: "seen"}[a.get("alive")]
            # no empty cell: the viewer's markdown drew a table with one as its header alone
            cells = [name, alive, a.get("state"), a.get("restarts"), a.get("pid"), a.get("doing")]
            lines.append("| " + " | ".join("-" if c is None or c == "" else str(c) for c in cells) + " |")
        self.rec.log("status/agents", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN))

    def _count(self, rel: str, t: float) -> None:
        import rerun as rr

        self._counts[rel] += 1
        self._totals[rel] += 1
        if self._window0 is None:
            self._window0 = t
        dt = t - self._window0
        if dt >= RATES_EVERY_S:
            self._rates = {k: n / dt for k, n in self._counts.items()}
            self._counts = defaultdict(int)
            self._window0 = t
            lines = ["| key | Hz | messages |", "| --- | ---: | ---: |"]
            for k in sorted(self._totals):
                lines.append(f"| {k} | {self._rates.get(k, 0.0):.1f} | {self._totals[k]} |")
            self._topics_doc = "\n".join(lines)
            self.rec.log("status/topics", rr.TextDocument(self._topics_doc, media_type=rr.MediaType.MARKDOWN))

    # -- the state, again ------------------------------------------------------------------------------
    def snapshot(self) -> None:
        """Log again, at the time of the last message, what the view shows as it is now (the agents, the topics'
        table, the marks on the surface, the current plan, the arm's pose): a browser handed the stream from
        here on (the gate keeps a rolling window) sees the state without the session before it."""
        import rerun as rr

        self.log_agents()
        if self._topics_doc is not None:
            self.rec.log("status/topics", rr.TextDocument(self._topics_doc, media_type=rr.MediaType.MARKDOWN))
        for k, (_gen, runs) in self._marks.items():
            self._log_runs(k, list(range(len(runs))))
        if self._last_plan is not None:
            self._draw_plan(self._last_plan)
        if self._last_q is not None:
            self.scene.log_pose(self.rec, list(self._last_q))


def _time_panel(*, replay: bool) -> Any:
    """The time panel: a replay's open on its slider, played from the start; a live view's collapsed (the live
    view's source is one the viewer follows: :data:`isac_arch.view._gate.LIVE_SCRIPT`)."""
    import rerun.blueprint as rrb

    if replay:
        return rrb.TimePanel(state="expanded", timeline="time", playback_speed=1.0)
    return rrb.TimePanel(state="collapsed", timeline="time")


def _series(name: str, origin: str, *, replay: bool) -> Any:
    import rerun.blueprint as rrb

    if replay:
        return rrb.TimeSeriesView(name=name, origin=origin)
    return rrb.TimeSeriesView(name=name, origin=origin, time_ranges=[rrb.VisibleTimeRange(
        "time", start=rrb.TimeRangeBoundary.cursor_relative(seconds=-LIVE_SERIES_WINDOW_S),
        end=rrb.TimeRangeBoundary.cursor_relative())])


def blueprint(layers: list[str], *, replay: bool = False) -> Any:
    """The view's layout: the arm in 3-D beside the flat surface (one view per layer of marks), the time series
    under them, the agents, topics and logs on the right; a replay's time panel (its slider) open."""
    import rerun.blueprint as rrb

    flats = [rrb.Spatial2DView(name=f"surface: {lay}", origin="surface",
                               contents=["/surface", f"/surface/{lay}/**", "/surface/plan/**"]) for lay in layers]
    if not flats:
        flats = [rrb.Spatial2DView(name="surface", origin="surface")]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Horizontal(rrb.Spatial3DView(name="arm", origin="world"), *flats, column_shares=[2] + [1] * len(flats)),
                rrb.Horizontal(_series("joint angles (rad)", "joints", replay=replay),
                               _series("tracking", "tracking", replay=replay),
                               _series("latent trajectory z(t)", "latent", replay=replay)),
                row_shares=[3, 2]),
            rrb.Vertical(
                rrb.TextDocumentView(name="agents", origin="status/agents"),
                rrb.TextLogView(name="commands and answers", origin="log"),
                rrb.TextDocumentView(name="topics", origin="status/topics"),
                row_shares=[3, 3, 2]),
            column_shares=[3, 1]),
        _time_panel(replay=replay),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=True,
    )
