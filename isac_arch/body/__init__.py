"""The body as a plug-in: a declared arm the core drives without knowing which one it is.

- :mod:`~isac_arch.body.spec`: :class:`BodySpec` (joints, tool, surfaces, cameras, sensors, gains, limits) and the
  ``isac_arch.bodies`` entry points (:func:`discover_bodies`, :func:`load_body`);
- :mod:`~isac_arch.body.physics`: :class:`BodyPhysics`, the body's MuJoCo simulation with named queries;
- :mod:`~isac_arch.body.kinematics`: Pinocchio free functions over the constant model of its arm;
- :mod:`~isac_arch.body.teaching`: kinesthetic teaching, a task that receives the physics;
- :mod:`~isac_arch.body.render`: offscreen pictures from its cameras.

Only the declaration is imported here: MuJoCo and Pinocchio load with the module that needs them.
"""

from .spec import BODIES_GROUP, DEFAULT_BODY, BodyError, BodySpec, SurfaceSpec, discover_bodies, load_body

__all__ = ["BODIES_GROUP", "DEFAULT_BODY", "BodyError", "BodySpec", "SurfaceSpec", "discover_bodies", "load_body"]
