"""Input mapping: device frame to robot frame, and forces back.

A haptic device in position mode (the paper's real setup) maps its workspace, scaled and offset,
onto the robot's; in rate mode (the paper's simulated setup) its displacement, or a stick's
deflection, commands the tip velocity. Axis map, signs and deadzone are configurable per device;
forces go back through the transposed axis map, saturated at the device's f_MAX.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.core import num
from app.core.messages import Device
from app.core.vectors import Vec3


@dataclass(frozen=True, slots=True, kw_only=True)
class DeviceMapping:
    """robot axis i = sign_i * device axis ``axes[i]``."""

    axes: tuple[int, int, int] = (0, 1, 2)
    signs: Vec3 = (1.0, 1.0, 1.0)
    deadzone: float = 0.0  # in device units, per axis
    position_scale: float = 4.0  # robot m per device unit (position mode)
    rate_gain: float = 2.0  # robot m/s per device unit (rate mode)
    max_abs: float = 1.0  # largest accepted device value per axis
    f_max: float = 7.0  # N the device can render


DEFAULT_MAPPINGS: dict[Device, DeviceMapping] = {
    # a Falcon-like device: +-5 cm of travel, so 5 cm commands 10 cm/s in rate mode
    "haptic": DeviceMapping(deadzone=0.001, position_scale=4.0, rate_gain=2.0, max_abs=0.1),
    # normalised sticks and keys: full deflection is 8 cm/s
    "gamepad": DeviceMapping(deadzone=0.12, position_scale=0.3, rate_gain=0.08, max_abs=1.0),
    "keyboard": DeviceMapping(deadzone=0.0, position_scale=0.3, rate_gain=0.06, max_abs=1.0),
}


def to_robot(vec: Vec3, m: DeviceMapping) -> Vec3:
    """Device vector to robot axes, with the deadzone removed (continuous at its edge)."""
    return (
        robot_axis(vec[m.axes[0]], m.signs[0], m.deadzone),
        robot_axis(vec[m.axes[1]], m.signs[1], m.deadzone),
        robot_axis(vec[m.axes[2]], m.signs[2], m.deadzone),
    )


def robot_axis(v: float, sign: float, deadzone: float) -> float:
    """One robot axis of :func:`to_robot` from its device axis ``v`` (plain floats)."""
    mag = abs(v) - deadzone
    return sign * math.copysign(mag, v) if mag > 0.0 else 0.0


def to_device_force(force: Vec3, m: DeviceMapping) -> Vec3:
    """Robot-frame force to the device frame, saturated at ``f_max``."""
    out = [0.0, 0.0, 0.0]
    for i in range(3):
        out[m.axes[i]] = m.signs[i] * force[i]
    n = num.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2)
    over = n > m.f_max
    if num.any_(over):
        s = num.where(over, m.f_max / num.where(over, n, 1.0), 1.0)
        out = [o * s for o in out]
    return (out[0], out[1], out[2])
