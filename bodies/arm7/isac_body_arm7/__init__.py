"""isac_body_arm7: a seven-joint arm on the table, holding a pen, declared as a body of isac-arch (entry point
``isac_arch.bodies: arm7``).

A KUKA-LBR-like chain (``arm7.xml``): shoulder 3 (``base_yaw``, ``sh_pitch``, ``upper_roll``), elbow 1, wrist 3
(``fore_roll``, ``wr_pitch``, ``wr_roll``), every other axis along its link as in the human arm. Upper arm
0.34 m, forearm 0.29 m, hand 0.07 m, pen 0.10 m (ISAC's: 0.30, 0.27, 0.08 and six joints), standing on a column
at the page's left (shoulder at world (-0.22, 0.40, 0.96) m, ISAC's at (0.20, 0, 1.10)). The same table and the
same A4 sheet at the same place as the ISAC arm's, with the same pen/paper contact, so a skill's page is the
same sheet. Seven joints for a pose (six) or a tip position (three): the arm is redundant, its elbow free to
swivel about the shoulder-wrist line; the tracker keeps it at the plan's joint reference in the task's null
space, and in teach mode the arm holds it itself, in the null space of the pen's pose (the core's teaching
session does so for any arm of more than six joints), while the teacher drags the pen.

Home (:data:`HOME_Q`): the pen 5.1 mm above the middle of the reach, every joint 0.52 rad or more inside its
limits, elbow bent 1.21 rad. Reach (:data:`REACH_MM`, the ISAC arm's band, 150 x 60 mm): a 40 mm digit anywhere in
it, on the page or 10 mm above it, is reached with the home pen orientation and 0.258 rad of joint margin at the
least (``sh_pitch``, at the band's near-right corner grown by half a digit).

The writing reaches further than :data:`REACH_MM`: the writing lines fill the whole sheet (issue 27; a taught
digit of each label planned and rehearsed at line centres y = 25-277 mm, starting at x = 12 and 155 mm, tracked
within 0.25 mm RMS, every joint 0.38 rad or more inside its limits).

The core drives it through :class:`~isac_arch.body.BodyPhysics` and :mod:`isac_arch.body.kinematics`; this
package declares it, and :mod:`isac_body_arm7.design` is how its home and reach were found.
"""

from __future__ import annotations

from pathlib import Path

from isac_arch.body import BodySpec, SurfaceSpec

__all__ = ["ARM7_XML", "BODY", "HOME_Q", "JOINT_NAMES", "PAGE_SIZE_MM", "REACH_MM"]

#: The one MJCF of the arm (MuJoCo and Pinocchio both load it).
ARM7_XML: Path = Path(__file__).with_name("arm7.xml")

JOINT_NAMES: tuple[str, ...] = ("base_yaw", "sh_pitch", "upper_roll", "elbow", "fore_roll", "wr_pitch", "wr_roll")

#: Home pose: pen tip 5 mm above the middle of the reach, the pen 57 deg above the page leaning back towards
#: the writer (ISAC's home pen), elbow bent, every joint 0.3 rad or more inside its limits
#: (:func:`isac_body_arm7.design.find_home`).
HOME_Q: tuple[float, ...] = (-0.32, 1.475, 0.316, 1.212, 0.183, 0.91, -0.386)

#: A4 page, mm (x right, y away from the writer).
PAGE_SIZE_MM: tuple[float, float] = (210.0, 297.0)

#: Where a 40 mm digit is reachable everywhere with the home pen orientation and 0.05 rad of joint margin, on
#: the page, mm: (x_min, y_min, x_max, y_max) (:func:`isac_body_arm7.design.reach_margin`).
REACH_MM: tuple[float, float, float, float] = (30.0, 120.0, 180.0, 180.0)

BODY = BodySpec(
    name="arm7",
    description="a 7-joint KUKA-like arm on a column at the page's left: a pen in the hand, an A4 sheet on the table",
    mjcf=ARM7_XML,
    joints=JOINT_NAMES,
    home=HOME_Q,
    tool="pen_tip",
    tool_geom="pen_tip_geom",
    tool_body="hand",
    links=("upper_arm", "forearm", "hand"),
    # the pen's tip on the paper (or through it, on the table below) is work, not a collision
    allowed_contacts=(("pen_tip_geom", "paper"), ("pen", "paper"), ("pen_tip_geom", "table")),
    surfaces=(SurfaceSpec(name="paper", site="paper", geom="paper", size_mm=PAGE_SIZE_MM, reach_mm=REACH_MM,
                          camera="page"),),
    cameras=("scene", "page"),
    force_sensor="wrist_force",
    torque_sensor="wrist_torque",
    # servo gains in position mode, per joint (N m / rad and N m s / rad)
    kp=(400.0, 400.0, 250.0, 250.0, 60.0, 60.0, 30.0),
    kd=(20.0, 20.0, 12.0, 10.0, 2.0, 2.0, 1.0),
    # the largest torque feed-forward a setpoint may carry, per joint, N m
    tau_limit_nm=(60.0, 60.0, 40.0, 40.0, 10.0, 10.0, 6.0),
    contact_threshold_n=0.02,
)
