"""A body, declared: what the core needs to know of an arm to drive it (ros2_control's description of a robot).

A body package declares one :class:`BodySpec` and registers it under the entry-point group ``isac_arch.bodies``
(in its ``pyproject.toml``: ``[project.entry-points."isac_arch.bodies"] myarm = "my_pkg:BODY"``). The config's
``body`` (``--body NAME`` on every verb) names the one a group drives. The core reads only the declaration and
the body's MJCF, through :class:`~isac_arch.body.BodyPhysics` (MuJoCo) and :mod:`isac_arch.body.kinematics`
(Pinocchio): it never imports a body package. See ``docs/writing-a-body.md``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from pathlib import Path

__all__ = ["BODIES_GROUP", "DEFAULT_BODY", "BodyError", "BodySpec", "SurfaceSpec", "discover_bodies", "load_body"]

BODIES_GROUP = "isac_arch.bodies"
#: the body a config names when it names none
DEFAULT_BODY = "isac"
log = logging.getLogger("isac.body")

_ERR_UNKNOWN = ("no body {name!r} is installed: the installed bodies are {known} (entry points "
                "'isac_arch.bodies'); install its package (pip install -e PATH) or pass --body with one of them")
_ERR_NONE = ("no body {name!r} is installed, and no body at all: install one (pip install -e sim for the ISAC arm) "
             "or a package that registers an 'isac_arch.bodies' entry point")


class BodyError(ValueError):
    """A body is missing, or its declaration disagrees with its MJCF; the message says which and what to do."""


@dataclass(frozen=True)
class SurfaceSpec:
    """A named work surface: a frame on its top face (``oMsurface``: x, y along it, z out of it) and its extent.

    Attributes
    ----------
    name : str
        What the body calls it; a skill asks for the body's default surface or names one.
    site : str
        MJCF site of the frame: its origin is the surface's near-left corner, on its top face.
    geom : str
        MJCF geom the tool touches.
    size_mm : (float, float)
        Extent along the frame's x and y, mm.
    reach_mm : (float, float, float, float)
        Where the tool reaches everywhere with its home orientation and the joints' margin, in the surface
        frame, mm: (x_min, y_min, x_max, y_max). A skill lays out its work inside it.
    camera : str or None
        A camera that looks down on it (a picture of what was done there), if the body has one.
    """

    name: str
    site: str
    geom: str
    size_mm: tuple[float, float]
    reach_mm: tuple[float, float, float, float]
    camera: str | None = None


@dataclass(frozen=True)
class BodySpec:
    """The declaration of a body: its joints, its tool, its surfaces, its sensors, its gains and its limits.

    Every name is one of the MJCF's; :class:`~isac_arch.body.BodyPhysics` checks them when it loads the file.

    Attributes
    ----------
    name : str
        The entry point's name (``--body NAME``).
    mjcf : Path
        The model file; MuJoCo simulates it and Pinocchio reads the arm from it (the arm is the first body tree
        of ``<worldbody>``, the rest of the scene after it).
    joints : tuple of str
        Joint names, in the order of every joint vector on the blackboard; ``n_joints`` is their count.
    home : tuple of float
        The home pose, rad, one per joint: the tool a little above the default surface, every joint well inside
        its limits. Teaching starts there.
    tool : str
        The tool frame: an MJCF site, which Pinocchio reads as an operational frame of the same name.
    tool_geom : str
        The tool's contact geom (what touches the surfaces).
    tool_body : str
        The body the tool is fixed to: a wrench on the tool is applied there.
    links : tuple of str
        The arm's bodies (a rehearsal checks that none of their geoms touches anything but work).
    allowed_contacts : tuple of (str, str)
        Geom pairs whose contact is work, not a collision (the tool on a surface, say).
    surfaces : tuple of SurfaceSpec
        The work surfaces; the first is the default.
    cameras : tuple of str
        Named MJCF cameras; the first is the default view.
    force_sensor, torque_sensor : str
        MJCF sensors of the wrist's force-torque sensor (``force`` and ``torque`` at one site).
    kp, kd : tuple of float
        Joint servo gains in position mode, N m/rad and N m s/rad, one per joint.
    tau_limit_nm : tuple of float
        The largest torque feed-forward a setpoint may carry, per joint, N m (a safety limit).
    contact_threshold_n : float
        Normal force above which the tool counts as touching a surface, N.
    description : str
        One line for ``isac bodies``.
    """

    name: str
    mjcf: Path
    joints: tuple[str, ...]
    home: tuple[float, ...]
    tool: str
    tool_geom: str
    tool_body: str
    links: tuple[str, ...]
    surfaces: tuple[SurfaceSpec, ...]
    cameras: tuple[str, ...]
    force_sensor: str
    torque_sensor: str
    kp: tuple[float, ...]
    kd: tuple[float, ...]
    tau_limit_nm: tuple[float, ...]
    allowed_contacts: tuple[tuple[str, str], ...] = ()
    contact_threshold_n: float = 0.02
    description: str = ""
    #: what a body package adds for its own tools (free-form)
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        n = len(self.joints)
        for what in ("home", "kp", "kd", "tau_limit_nm"):
            if len(getattr(self, what)) != n:
                raise BodyError(f"body {self.name!r}: {what} has {len(getattr(self, what))} values, expected one per "
                                f"joint ({n}: {', '.join(self.joints)})")
        if not self.surfaces:
            raise BodyError(f"body {self.name!r} declares no work surface: declare at least one SurfaceSpec")
        if not self.cameras:
            raise BodyError(f"body {self.name!r} declares no camera: declare at least one MJCF camera")
        object.__setattr__(self, "mjcf", Path(self.mjcf))

    @property
    def n_joints(self) -> int:
        """How many joints: the length of every joint vector on the blackboard and in the models."""
        return len(self.joints)

    def surface(self, name: str | None = None) -> SurfaceSpec:
        """The surface ``name``, or the default one (the first)."""
        if name is None:
            return self.surfaces[0]
        for s in self.surfaces:
            if s.name == name:
                return s
        raise BodyError(f"body {self.name!r} has no surface {name!r}: expected one of "
                        f"{[s.name for s in self.surfaces]}")

    def describe(self) -> dict:
        """What ``isac bodies`` and a skill's context show of it (JSON-able)."""
        return {"name": self.name, "description": self.description, "mjcf": str(self.mjcf),
                "joints": list(self.joints), "n_joints": self.n_joints, "tool": self.tool,
                "surfaces": [{"name": s.name, "size_mm": list(s.size_mm), "reach_mm": list(s.reach_mm),
                              "camera": s.camera} for s in self.surfaces],
                "cameras": list(self.cameras)}


def discover_bodies() -> dict[str, BodySpec]:
    """Every installed body, by name; a broken one is logged and skipped, not fatal."""
    found: dict[str, BodySpec] = {}
    for ep in entry_points(group=BODIES_GROUP):
        try:
            spec = ep.load()
            spec = spec() if callable(spec) and not isinstance(spec, BodySpec) else spec
        except Exception as exc:
            log.error("body entry point %s = %s cannot be loaded: %s", ep.name, ep.value, exc)
            continue
        if not isinstance(spec, BodySpec):
            log.error("body entry point %s = %s is not an isac_arch.body.BodySpec", ep.name, ep.value)
            continue
        if spec.name != ep.name:
            log.error("body entry point %s declares the name %r: keeping it under %r", ep.name, spec.name, ep.name)
        found.setdefault(ep.name, spec)
    return found


def load_body(name: str | None = None) -> BodySpec:
    """The installed body ``name`` (default :data:`DEFAULT_BODY`); :class:`BodyError` says which are installed."""
    name = name or DEFAULT_BODY
    bodies = discover_bodies()
    if name not in bodies:
        raise BodyError(_ERR_UNKNOWN.format(name=name, known=sorted(bodies)) if bodies
                        else _ERR_NONE.format(name=name))
    return bodies[name]
