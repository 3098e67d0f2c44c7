"""isac_sim: the simulated ISAC right arm (MuJoCo physics, Pinocchio kinematics), the teacher
that demonstrates digits by dragging its pen, the ink it leaves, and their benchmark.

Modules: ``physics`` (ArmPhysics), ``kinematics`` (Pinocchio free functions), ``digits``
(data and teacher paths), ``teaching`` (the kinesthetic-teaching task), ``ink``,
``render``, ``bench``.
"""

import os as _os

# Headless: MuJoCo picks its OpenGL backend when first imported, so choose it here, before
# any submodule imports mujoco (an explicit MUJOCO_GL in the environment wins).
_os.environ.setdefault("MUJOCO_GL", "osmesa")
