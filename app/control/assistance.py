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

import numpy as np

from app.core import num
from app.core.num import Flag, Real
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


def classify(m: Real, slope: Real, *, th_d: Real, th_m: Real) -> AanMode:
    """The operator's state from the distance and its slope (per run in a batch)."""
    if not (num.is_batch(m) or num.is_batch(slope) or num.is_batch(th_d) or num.is_batch(th_m)):
        if m <= th_d:
            return "reached"
        if slope <= -th_m:
            return "closer"
        if slope >= th_m:
            return "away"
        return "steady"
    return num.where(
        m <= th_d,
        "reached",
        num.where(slope <= -th_m, "closer", num.where(slope >= th_m, "away", "steady")),
    )


@dataclass(frozen=True, slots=True)
class AanState:
    mode: AanMode = "start"
    tau: float = 0.0  # seconds in the current mode (steady and away share it)
    k: float = 0.0
    history: tuple[tuple[float, float], ...] = ()  # (t, m) over the slope window
    since: float = -math.inf  # the slope counts from here: when the goal last jumped


def _front(history: tuple[tuple[float, Real], ...], since: Real) -> tuple[Real, Real]:
    """The oldest (t, m) of the window at or after ``since`` (the times are the runs' clock)."""
    if not num.is_batch(since):
        for t0, m0 in history:
            if t0 >= since:
                return t0, m0
        return history[-1]
    runs = np.asarray(since)
    old = runs <= history[0][0]
    if old.all():  # no goal jumped within the window: the window's front for every run
        return history[0][0], np.broadcast_to(history[0][1], runs.shape)  # type: ignore[return-value]
    times = np.array([h[0] for h in history])
    j = np.minimum(np.searchsorted(times, runs, side="left"), len(history) - 1)
    ms = np.stack([np.broadcast_to(h[1], runs.shape) for h in history])
    return times[j], ms[j, np.arange(runs.shape[0])]  # type: ignore[return-value]


def aan_step(
    state: AanState,
    *,
    m: Real,
    t: float,
    dt: float,
    params: AanParams,
    fresh: Flag = False,
) -> tuple[AanState, Real]:
    """Advance the stiffness state machine; returns the state and |f|.

    ``fresh``: the goal jumped this tick, so the distance's slope starts again from here (its
    history means nothing). Per run in a batch (:mod:`app.core.num`).
    """
    hist = (*state.history, (t, m))
    while len(hist) > 2 and hist[1][0] <= t - params.slope_window_s:
        hist = hist[1:]
    since = num.where(fresh, t, state.since)
    t0, m0 = _front(hist, since)
    moved = t > t0
    slope = num.where(moved, (m - m0) / num.where(moved, t - t0, 1.0), 0.0)
    mode = classify(m, slope, th_d=params.th_d, th_m=params.th_m)
    steady_or_away = ((mode == "steady") | (mode == "away")) & (
        (state.mode == "steady") | (state.mode == "away")
    )
    tau = num.where((mode == state.mode) | steady_or_away, state.tau + dt, 0.0)
    k = state.k
    rate = params.delta * dt
    reached = mode == "reached"
    up = ((mode == "steady") & (tau > params.xi_s)) | ((mode == "away") & (tau > params.xi_a))
    down = (mode == "closer") & (tau > params.xi_c)
    k = num.where(reached, k - rate, num.where(up, k + rate, num.where(down, k - rate, k)))
    k = num.minimum(num.maximum(k, 0.0), params.k_max)
    return AanState(mode, tau, k, hist, since), aan_magnitude(k, m, f_max=params.f_max)


def aan_magnitude(k: Real, m: Real, *, f_max: Real) -> Real:
    """|f| of assist-as-needed at stiffness ``k`` and distance ``m``: one definition for the
    server's tick and a device bridge rendering the same law at its own rate."""
    return num.minimum(k * m, f_max)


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
    return FixedState(values, total), num.maximum(total, 0.0) / window


def fixed_magnitude(m: Real, speed: Real, *, params: FixedParams) -> Real:
    """Unfiltered |f| of fixed assistance: Hooke's law plus damping, nothing inside th_D."""
    inside = m <= params.th_d
    if num.all_(inside):
        return 0.0
    return num.where(inside, 0.0, num.minimum(params.k * m + params.b * speed, params.f_max))


def toward(goal: Vec3, tip: Vec3, magnitude: Real) -> Vec3:
    """A force of ``magnitude`` from the tip toward the goal."""
    dx, dy, dz = goal[0] - tip[0], goal[1] - tip[1], goal[2] - tip[2]
    m = num.sqrt(dx * dx + dy * dy + dz * dz)
    none = (m <= 1e-9) | (magnitude <= 0.0)
    if num.all_(none):
        return ZERO
    s = num.where(none, 0.0, magnitude / num.where(none, 1.0, m))
    return (dx * s, dy * s, dz * s)
