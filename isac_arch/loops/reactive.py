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

__all__ = ["SafetyLimits", "SpikeFilter", "TAU_LIMIT_NM", "check_safety"]

#: the largest torque feed-forward the arm takes from a setpoint, per joint, N m (the actuator's default
#: ``tau_limit_nm``; the rehearsal clips with the same)
TAU_LIMIT_NM: tuple[float, ...] = (60.0, 60.0, 40.0, 40.0, 10.0, 10.0)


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
        f = float(np.sqrt(wrist_force @ wrist_force))  # not np.linalg.norm: this runs every control step
        if f > limits.wrench_limit_n:
            return f"wrist force {f:.1f} N above the limit {limits.wrench_limit_n:.1f} N"
    if q is not None and joint_limits is not None:
        room = np.minimum(q - joint_limits[:, 0], joint_limits[:, 1] - q)
        if room.min() < limits.joint_margin_rad:
            j = int(np.flatnonzero(room < limits.joint_margin_rad)[0])
            return (f"joint {j} at {q[j]:.3f} rad is within {limits.joint_margin_rad} rad of its limits "
                    f"[{joint_limits[j, 0]:.3f}, {joint_limits[j, 1]:.3f}]")
    return None


@dataclass
class SpikeFilter:
    """Passes on the reason to stop from the arm's own sensors, step by step, as the reactive loop acts on it.

    A force over its limit counts only when seen in two control steps in a row: MuJoCo's soft contact gives
    one-step spikes (16.4 N in one 2 ms step of a demonstration whose force stays under 9 N), which no real
    force sensor of ~250 Hz bandwidth would read. A joint at its limit stops at once. The actuator and the
    internal rehearsal judge with the same filter, so a plan the rehearsal passes is not stopped on the arm
    by a rule the rehearsal did not apply.
    """

    over_before: bool = False  # the last control step's sensors were over a force limit

    def __call__(self, reason: str | None) -> str | None:
        if reason and not reason.startswith("joint") and not self.over_before:
            self.over_before = True
            return None
        if not reason:
            self.over_before = False
        return reason
