"""Closed-loop control: (desired d, measured tip a) -> motor commands.

Eversion is proportional on the length error plus a feed-forward that cancels the passive growth
pressure causes. Steering is proportional-derivative on the three motor-angle errors, with the
gains scaled by the body length because the steering dynamics slow down as the robot grows. No
integral terms (they hurt telepresence, as the appendix says). The derivative is low-passed
because the tracker's millimetre noise over a 10 ms tick is a large angle rate.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.core import num
from app.core.kinematics import motor_error_scalar
from app.core.messages import MotorCommand
from app.core.vectors import Vec3

Vec4 = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True, kw_only=True)
class ControlGains:
    """Hand-tuned defaults that track well in the simulator."""

    kp_steer: float = 4.0  # 1/s at the reference length
    kd_steer: float = 0.08  # s at the reference length
    length_ref_m: float = 0.5
    derivative_tau_s: float = 0.03
    kp_eversion: float = 3.0  # 1/s
    ff_passive_per_pa: float = 2.0e-6  # estimate of the passive growth, m/s per Pa over yield
    pressure_yield_pa: float = 2000.0
    epsilon: float = 0.3  # redistribution


@dataclass(frozen=True, slots=True)
class ControlState:
    psi: Vec4 = (0.0, 0.0, 0.0, 0.0)
    dpsi: Vec3 = (0.0, 0.0, 0.0)
    primed: bool = False


def control_step(
    state: ControlState,
    desired: Vec3,
    tip: Vec3,
    pressure: float,
    dt: float,
    *,
    gains: ControlGains,
) -> tuple[ControlState, MotorCommand, Vec4]:
    """One control period: returns the new state, the motor command and the error psi."""
    psi = motor_error_scalar(desired, tip, gains.epsilon)
    length = num.sqrt(tip[0] ** 2 + tip[1] ** 2 + tip[2] ** 2)
    scale = length / gains.length_ref_m
    if state.primed:  # the runs of a batch tick together, so this is one bool for all
        a = 1.0 - num.exp(-dt / gains.derivative_tau_s)
        p0, q0 = state.psi, state.dpsi
        inv = 1.0 / dt
        dpsi = (
            q0[0] + a * ((psi[0] - p0[0]) * inv - q0[0]),
            q0[1] + a * ((psi[1] - p0[1]) * inv - q0[1]),
            q0[2] + a * ((psi[2] - p0[2]) * inv - q0[2]),
        )
    else:
        dpsi = (0.0, 0.0, 0.0)
    kp, kd = gains.kp_steer * scale, gains.kd_steer * scale
    over = num.maximum(pressure - gains.pressure_yield_pa, 0.0)
    cmd = MotorCommand(
        kp * psi[0] + kd * dpsi[0],
        kp * psi[1] + kd * dpsi[1],
        kp * psi[2] + kd * dpsi[2],
        gains.kp_eversion * psi[3] - gains.ff_passive_per_pa * over,
    )
    return ControlState(psi, dpsi, True), cmd, psi


def hold_brake(cmd: MotorCommand, *, tip: Vec3, velocity: Vec3, damping: float) -> MotorCommand:
    """In a hold, also damp the measured growth rate (m/s of reel per m/s of growth).

    The P term alone brakes the reel only once a length error has built up, and at full speed
    the reel runs ahead of what the body can evert, so it must first slow down by itself: the
    tip went on ~5 mm. Damping the growth the tracker measures reverses the reel from the first
    tick of the hold (DESIGN.md, "Safety"). Tracking leaves it out: it would lag the operator.
    """
    length = num.sqrt(tip[0] * tip[0] + tip[1] * tip[1] + tip[2] * tip[2])
    grown = length > 0.0
    if not num.any_(grown):
        return cmd
    rate = (velocity[0] * tip[0] + velocity[1] * tip[1] + velocity[2] * tip[2]) / num.where(
        grown, length, 1.0
    )
    return MotorCommand(
        cmd.s1, cmd.s2, cmd.s3, num.where(grown, cmd.reel - damping * rate, cmd.reel)
    )
