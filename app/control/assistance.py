"""Haptic guidance: assist-as-needed and fixed assistance, both pulling toward the goal.

Assist-as-needed (the paper's state machine, read as DESIGN.md fixes it): the distance m to the
goal and its slope classify the operator as reached (m <= th_D), getting closer (slope <= -th_M),
moving away (slope >= th_M) or steady. A counter tau measures the time spent in the current state
(steady and moving away share it). Only once tau exceeds that state's reaction time xi does the
stiffness k change: up by Delta per second while steady or moving away, down while getting closer;
reached lowers it at once. k stays in [0, k_MAX] and |f| = min(k m, f_MAX). Times are seconds, so
the behaviour does not depend on the control rate.

Fixed assistance: |f| = min(k m + b |v|, f_MAX), zero inside th_D, smoothed by a moving average
over 0.5 s (the paper's 50 samples at 100 Hz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from app.core.vectors import ZERO, Vec3

AanMode = Literal["start", "reached", "steady", "away", "closer"]


@dataclass(frozen=True, slots=True, kw_only=True)
class AanParams:
    """Defaults: the paper's final table."""

    f_max: float = 7.0  # N
    k_max: float = 50.0  # N/m
    delta: float = 20.0  # N/m per second
    th_d: float = 0.030  # m
    th_m: float = 0.01  # m/s
    xi_s: float = 1.0  # s
    xi_c: float = 3.0  # s
    xi_a: float = 1.0  # s
    slope_window_s: float = 0.1  # the slope of m is taken over this window


@dataclass(frozen=True, slots=True, kw_only=True)
class FixedParams:
    f_max: float = 7.0  # N
    k: float = 10.0  # N/m
    b: float = 0.1  # N s/m
    th_d: float = 0.030  # m
    window_s: float = 0.5  # moving average (50 samples at 100 Hz)


def classify(m: float, slope: float, *, th_d: float, th_m: float) -> AanMode:
    if m <= th_d:
        return "reached"
    if slope <= -th_m:
        return "closer"
    if slope >= th_m:
        return "away"
    return "steady"


@dataclass(frozen=True, slots=True)
class AanState:
    mode: AanMode = "start"
    tau: float = 0.0  # seconds in the current mode (steady and away share it)
    k: float = 0.0
    history: tuple[tuple[float, float], ...] = ()  # (t, m) over the slope window


def aan_step(
    state: AanState, *, m: float, t: float, dt: float, params: AanParams
) -> tuple[AanState, float]:
    """Advance the stiffness state machine; returns the state and |f|."""
    hist = (*state.history, (t, m))
    while len(hist) > 2 and hist[1][0] <= t - params.slope_window_s:
        hist = hist[1:]
    t0, m0 = hist[0]
    slope = (m - m0) / (t - t0) if t > t0 else 0.0
    mode = classify(m, slope, th_d=params.th_d, th_m=params.th_m)
    shared = {mode, state.mode} <= {"steady", "away"}
    tau = state.tau + dt if (mode == state.mode or shared) else 0.0
    k = state.k
    rate = params.delta * dt
    if mode == "reached":
        k -= rate
    elif (mode == "steady" and tau > params.xi_s) or (mode == "away" and tau > params.xi_a):
        k += rate
    elif mode == "closer" and tau > params.xi_c:
        k -= rate
    k = min(max(k, 0.0), params.k_max)
    return AanState(mode, tau, k, hist), aan_magnitude(k, m, f_max=params.f_max)


def aan_magnitude(k: float, m: float, *, f_max: float) -> float:
    """|f| of assist-as-needed at stiffness ``k`` and distance ``m``: one definition for the
    server's tick and a device bridge rendering the same law at its own rate."""
    return min(k * m, f_max)


def reset_slope(state: AanState) -> AanState:
    """Forget the distance history (the goal jumped, so its slope means nothing)."""
    return AanState(state.mode, state.tau, state.k, ())


@dataclass(frozen=True, slots=True)
class FixedState:
    """The moving-average window over |f| (starts full of zeros, as the reference does)."""

    values: tuple[float, ...] = ()
    total: float = 0.0


def fixed_step(
    state: FixedState, *, m: float, speed: float, dt: float, params: FixedParams
) -> tuple[FixedState, float]:
    """Push the unfiltered magnitude through the moving average; returns the filtered |f|."""
    window = max(1, round(params.window_s / dt))
    raw = fixed_magnitude(m, speed, params=params)
    values = (*state.values, raw)
    total = state.total + raw
    if len(values) > window:
        total -= sum(values[: len(values) - window])
        values = values[len(values) - window :]
    return FixedState(values, total), max(total, 0.0) / window


def fixed_magnitude(m: float, speed: float, *, params: FixedParams) -> float:
    """Unfiltered |f| of fixed assistance: Hooke's law plus damping, nothing inside th_D."""
    if m <= params.th_d:
        return 0.0
    return min(params.k * m + params.b * speed, params.f_max)


def toward(goal: Vec3, tip: Vec3, magnitude: float) -> Vec3:
    """A force of ``magnitude`` from the tip toward the goal."""
    dx, dy, dz = goal[0] - tip[0], goal[1] - tip[1], goal[2] - tip[2]
    m = math.sqrt(dx * dx + dy * dy + dz * dz)
    if m <= 1e-9 or magnitude <= 0.0:
        return ZERO
    s = magnitude / m
    return (dx * s, dy * s, dz * s)
