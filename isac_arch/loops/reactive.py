"""The reactive loop: perceptual agent → actuator agent, no deliberation.

It runs inside the actuator agent's control step (so its latency is bounded by one control step, at the
control rate, default 500 Hz): every step the arm's own force and joint sensors are checked, and so is
every force percept that arrives on the blackboard. A force percept above the limit, a force from the
arm's own sensors above it in two control steps in a row (a one-step spike of the simulated contact is no
sensor reading), or a joint within the margin of its limit, stops the arm: an ``estop`` event, then the arm holds still (servos on the angles it
had) and refuses setpoints until a ``reset`` control command.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["SafetyLimits", "check_safety"]


@dataclass(frozen=True)
class SafetyLimits:
    force_limit_n: float = 15.0  # tool-tip contact (normal) force; a skill working on a surface presses ~2 N
    wrench_limit_n: float = 60.0  # wrist force-torque sensor, force norm
    joint_margin_rad: float = 0.02  # "approaching its limit"


def check_safety(limits: SafetyLimits, *, q: NDArray[np.float64] | None = None,
                 joint_limits: NDArray[np.float64] | None = None, contact_force: float | None = None,
                 wrist_force: NDArray[np.float64] | None = None) -> str | None:
    """The reason to stop now, or None. Pure: the actuator calls it every control step."""
    if contact_force is not None and contact_force > limits.force_limit_n:
        return f"contact force {contact_force:.2f} N above the limit {limits.force_limit_n:.2f} N"
    if wrist_force is not None:
        f = float(np.linalg.norm(wrist_force))
        if f > limits.wrench_limit_n:
            return f"wrist force {f:.1f} N above the limit {limits.wrench_limit_n:.1f} N"
    if q is not None and joint_limits is not None:
        lo = q - joint_limits[:, 0]
        hi = joint_limits[:, 1] - q
        near = np.flatnonzero(np.minimum(lo, hi) < limits.joint_margin_rad)
        if near.size:
            j = int(near[0])
            return (f"joint {j} at {q[j]:.3f} rad is within {limits.joint_margin_rad} rad of its limits "
                    f"[{joint_limits[j, 0]:.3f}, {joint_limits[j, 1]:.3f}]")
    return None
