"""isac_sim: the simulated ISAC right arm, declared as a body of isac-arch (entry point ``isac_arch.bodies: isac``).

Six revolute joints with human-like lengths and limits (``arm.xml``: shoulder 3, elbow 1, wrist 2), a pen held
in the hand as its tool, an A4 sheet of paper on the table as its work surface (the arm reaches all of it with
the pen on it), a wrist force-torque sensor and two cameras. The core drives it through :class:`~isac_arch.body.BodyPhysics` and
:mod:`isac_arch.body.kinematics`; this package only declares it.
"""

from __future__ import annotations

from pathlib import Path

from isac_arch.body import BodySpec, SurfaceSpec

__all__ = ["ARM_XML", "BODY", "HOME_Q", "JOINT_NAMES", "PAGE_SIZE_MM", "WRITING_BAND_MM"]

#: The one MJCF of the arm (MuJoCo and Pinocchio both load it).
ARM_XML: Path = Path(__file__).with_name("arm.xml")

JOINT_NAMES: tuple[str, ...] = ("sh_flex", "sh_abd", "sh_rot", "elbow", "wr_flex", "wr_dev")

#: Home pose: pen tip ~5 mm above the page at the centre of the writing band, elbow bent, every joint well
#: inside its limits (found by regularised IK).
HOME_Q: tuple[float, ...] = (0.175, 0.282, -0.339, 1.597, -0.343, -0.134)

#: A4 page, mm (x right, y away from the body).
PAGE_SIZE_MM: tuple[float, float] = (210.0, 297.0)

#: The surface's ``reach_mm``, mm: (x_min, y_min, x_max, y_max); 150 x 60 mm. A 40 mm digit anywhere inside it is
#: reachable with the home pen orientation and joint margin: where the teacher lays a demonstration (at its
#: middle, on the teaching sheet). The writing reaches further: the writing lines fill the whole sheet
#: (:func:`isac_handwriting.page.writing_lines_mm`), since the tracker holds the pen's position, not its
#: orientation; measured (issue 27), a taught digit of each label planned and rehearsed in MuJoCo at line centres
#: y = 25-277 mm, starting at x = 12 mm and at x = 155 mm (ending up to x = 195 mm), tracked within 0.25 mm RMS, every joint 0.2 rad or
#: more inside its limits; with the home orientation held (the teacher's grip) all the sheet is reached but
#: its near-left corner (x < 70 mm with y < 100 mm).
WRITING_BAND_MM: tuple[float, float, float, float] = (30.0, 120.0, 180.0, 180.0)

BODY = BodySpec(
    name="isac",
    description="the ISAC humanoid's right arm: 6 joints, a pen in the hand, an A4 sheet on the table",
    mjcf=ARM_XML,
    joints=JOINT_NAMES,
    home=HOME_Q,
    tool="pen_tip",
    tool_geom="pen_tip_geom",
    tool_body="hand",
    links=("upper_arm", "forearm", "hand"),
    # the pen's tip on the paper (or through it, on the desk below) is work, not a collision
    allowed_contacts=(("pen_tip_geom", "paper"), ("pen", "paper"), ("pen_tip_geom", "table")),
    surfaces=(SurfaceSpec(name="paper", site="paper", geom="paper", size_mm=PAGE_SIZE_MM, reach_mm=WRITING_BAND_MM,
                          camera="page"),),
    cameras=("scene", "page"),
    force_sensor="wrist_force",
    torque_sensor="wrist_torque",
    # servo gains in position mode, per joint (N m / rad and N m s / rad)
    kp=(400.0, 400.0, 250.0, 200.0, 60.0, 60.0),
    kd=(20.0, 20.0, 12.0, 8.0, 2.0, 2.0),
    # the largest torque feed-forward a setpoint may carry, per joint, N m
    tau_limit_nm=(60.0, 60.0, 40.0, 40.0, 10.0, 10.0),
    contact_threshold_n=0.02,
)
