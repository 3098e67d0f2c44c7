"""How arm7's home pose and reach were found: regularised inverse kinematics on its own MJCF.

Run ``python -m isac_body_arm7.design`` to find them again; the numbers it prints are the ones committed in
:mod:`isac_body_arm7` (``HOME_Q``, ``REACH_MM``). Pinocchio style: the constant model from
:func:`isac_arch.body.kinematics.build_model`, a scratch data, free functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from isac_arch.body import BodySpec
from isac_arch.body import kinematics as kin

__all__ = ["HOME_HEIGHT_MM", "PEN_UP_WORLD", "ReachReport", "find_home", "pen_axis", "reach_margin"]

#: the pen tip's height above the page at home, mm
HOME_HEIGHT_MM = 5.0
#: the pen's direction from tip to top at home, world frame: the ISAC arm's at its home (57 deg above the page,
#: leaning back towards the writer and to the left), as a person holds a pen
PEN_UP_WORLD: NDArray[np.float64] = np.array([-0.22801224, -0.49884267, 0.83616171])
#: the pen's direction from grip to tip in the hand frame (arm7.xml: 30 deg off the hand's axis)
PEN_TIP_DIR_HAND: NDArray[np.float64] = np.array([-0.5, 0.0, np.sqrt(3.0) / 2.0])
#: the posture the home's regulariser pulls to: facing the page, leaning to it, elbow and wrist bent
Q_NOMINAL: NDArray[np.float64] = np.array([0.0, 0.9, 0.0, 1.4, 0.0, 0.8, 0.0])


def pen_axis(model: pin.Model, data: pin.Data, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """The pen's direction from tip to top in the world, shape (3,), at joint angles ``q`` (n_joints,)."""
    oMtool = kin.tool_placement(model, data, q)  # the site's frame is the hand's
    return -oMtool.rotation @ PEN_TIP_DIR_HAND


def find_home(spec: BodySpec, *, centre_mm: tuple[float, float] | None = None, margin: float = 0.3,
              regularisation: float = 0.02, q_nominal: NDArray[np.float64] = Q_NOMINAL) -> NDArray[np.float64]:
    """The home pose: the pen tip ``HOME_HEIGHT_MM`` above ``centre_mm`` (default: the middle of the reach), the
    pen along :data:`PEN_UP_WORLD`, every joint ``margin`` rad inside its limits, nearest ``q_nominal``.

    Regularised least squares (``scipy.optimize.least_squares``, bounded)::

        min_q ||p(q) - p_des||^2 / (1 mm)^2 + ||a(q) - a_des||^2 / (0.01)^2 + regularisation ||q - q_nominal||^2

    The seventh joint makes the pose task redundant (the pen's roll about its axis is free too): the regulariser
    picks the posture.

    Returns
    -------
    ndarray of shape (n_joints,)
    """
    from scipy.optimize import least_squares

    model = kin.build_model(spec)
    data = model.createData()
    surface = spec.surface()
    if centre_mm is None:
        x0, y0, x1, y1 = surface.reach_mm
        centre_mm = ((x0 + x1) / 2.0, (y0 + y1) / 2.0)
    oMs = kin.surface_placement(spec)
    p_des = oMs.act(np.array([centre_mm[0], centre_mm[1], HOME_HEIGHT_MM]) / 1000.0)
    a_des = PEN_UP_WORLD / np.linalg.norm(PEN_UP_WORLD)
    lo, hi = model.lowerPositionLimit + margin, model.upperPositionLimit - margin

    def residual(q: NDArray[np.float64]) -> NDArray[np.float64]:
        p = kin.tool_position(model, data, q)
        return np.r_[(p - p_des) * 1000.0, (pen_axis(model, data, q) - a_des) * 100.0,
                     np.sqrt(regularisation) * (q - q_nominal)]

    sol = least_squares(residual, np.clip(q_nominal, lo, hi), bounds=(lo, hi), xtol=1e-14, ftol=1e-14, gtol=1e-14)
    return sol.x


@dataclass(frozen=True)
class ReachReport:
    """What :func:`reach_margin` found: the least joint margin over the grid and where (surface mm)."""

    min_margin_rad: float
    worst_joint: str
    worst_point_mm: tuple[float, float, float]
    n_points: int


def reach_margin(spec: BodySpec, q_home: NDArray[np.float64], reach_mm: tuple[float, float, float, float], *,
                 digit_mm: float = 40.0, lift_mm: float = 10.0, step_mm: float = 10.0) -> ReachReport:
    """The least joint margin (rad) with which the tool, at its home orientation, reaches every point of a digit
    of ``digit_mm`` centred anywhere in ``reach_mm``: IK (:func:`isac_arch.body.kinematics.inverse_kinematics`,
    warm-started from home, as a demonstration's reachability check does) on a grid every ``step_mm`` over the
    reach grown by half a digit, on the page and ``lift_mm`` above it.

    Raises :class:`~isac_arch.body.kinematics.InverseKinematicsError` where no joint angles reach a point.
    """
    model = kin.build_model(spec)
    data = model.createData()
    R0 = kin.tool_placement(model, data, q_home).rotation.copy()
    oMs = kin.surface_placement(spec)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    h = digit_mm / 2.0
    x0, y0, x1, y1 = reach_mm
    xs = np.arange(x0 - h, x1 + h + 1e-9, step_mm)
    ys = np.arange(y0 - h, y1 + h + 1e-9, step_mm)
    best = (np.inf, "", (0.0, 0.0, 0.0))
    n = 0
    for z in (0.0, lift_mm):
        for x in xs:
            q = np.asarray(q_home, float)
            for y in ys:
                p = oMs.act(np.array([x, y, z]) / 1000.0)
                q = kin.inverse_kinematics(model, data, pin.SE3(R0, p), q, tol=1e-8, max_iter=100)
                m = np.minimum(q - lo, hi - q)
                j = int(np.argmin(m))
                n += 1
                if m[j] < best[0]:
                    best = (float(m[j]), spec.joints[j], (float(x), float(y), float(z)))
    return ReachReport(best[0], best[1], best[2], n)


if __name__ == "__main__":  # pragma: no cover - the design script
    from isac_body_arm7 import BODY

    q = find_home(BODY)
    print("HOME_Q =", tuple(round(float(v), 3) for v in q))
    model = kin.build_model(BODY)
    data = model.createData()
    oMs = kin.surface_placement(BODY)
    p = oMs.actInv(kin.tool_placement(model, data, np.round(q, 3)).translation) * 1000.0
    print("tip on the page (mm):", p.round(2), "pen axis:", pen_axis(model, data, np.round(q, 3)).round(3))
    lim = np.c_[model.lowerPositionLimit, model.upperPositionLimit]
    print("margins (rad):", np.minimum(q - lim[:, 0], lim[:, 1] - q).round(3))
    print(reach_margin(BODY, np.round(q, 3), BODY.surface().reach_mm))
