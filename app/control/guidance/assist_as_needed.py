"""Assist-as-needed: the paper's state machine raises and lowers a stiffness toward the goal.

The distance m to the goal and its slope classify the operator as reached (m <= th_D), getting
closer (slope <= -th_M), moving away (slope >= th_M) or steady. A counter tau measures the time
spent in the current state (steady and moving away share it). Only once tau exceeds that state's
reaction time xi does the stiffness k change: up by Delta per second while steady or moving
away, down while getting closer; reached lowers it at once. k stays in [0, k_MAX] and
|f| = min(k m, f_MAX). Times are seconds, so the behaviour does not depend on the control rate.
Defaults: the paper's final table (docs/design.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from app.control.guidance import radial
from app.control.guidance.law import Context, ForceLaw, vec
from app.core import num
from app.core.kernel import per_run
from app.core.num import Flag, Real
from app.core.vectors import Vec3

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


MODES: tuple[AanMode, ...] = ("start", "reached", "steady", "away", "closer")
_REACHED, _STEADY, _AWAY, _CLOSER = 1, 2, 3, 4  # their places in MODES


def classify(m: float, slope: float, *, th_d: float, th_m: float) -> AanMode:
    """The operator's state from the distance and its slope (one run; a batch classifies
    inside :func:`aan_step`)."""
    return MODES[mode_of(m, slope, th_d, th_m)]


def mode_of(m: float, slope: float, th_d: float, th_m: float) -> int:
    """:func:`classify` as the mode's place in :data:`MODES`."""
    if m <= th_d:
        return _REACHED
    if slope <= -th_m:
        return _CLOSER
    if slope >= th_m:
        return _AWAY
    return _STEADY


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
    if num.all_(runs <= history[0][0]):  # type: ignore[arg-type]  # no jump in the window
        return history[0]
    times = np.array([h[0] for h in history])
    j = np.minimum(np.searchsorted(times, runs, side="left"), len(history) - 1)
    ms = np.empty((len(history), runs.shape[0]))
    for i, h in enumerate(history):
        ms[i] = h[1]  # (a float or the runs' array: assignment broadcasts, at no call's cost)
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
    history means nothing). Per run in a batch (fields that are (N,) arrays: :func:`aan_one`).
    """
    hist = (*state.history, (t, m))
    while len(hist) > 2 and hist[1][0] <= t - params.slope_window_s:
        hist = hist[1:]
    since = num.where(fresh, t, state.since)
    before = (num.index_in(MODES, state.mode), state.tau, state.k)
    mode, tau, k, magnitude = aan_one(m, t, dt, _front(hist, since), before, params)
    return AanState(num.name_in(MODES, mode), tau, k, hist, since), magnitude


@per_run
def aan_one(
    m: float,
    t: float,
    dt: float,
    front: tuple[float, float],
    before: tuple[int, float, float],
    p: AanParams,
) -> tuple[int, float, float, float]:
    """:func:`aan_step` past the slope window, on plain numbers (per run in a batch): (the
    mode's place in :data:`MODES`, tau, k, |f|) from the distance ``m`` at ``t``, the window's
    front (t0, m0) and the mode's place, tau and k before."""
    (t0, m0), (mode0, tau0, k0) = front, before
    slope = (m - m0) / (t - t0) if t > t0 else 0.0
    mode = mode_of(m, slope, p.th_d, p.th_m)
    steady_or_away = mode in (_STEADY, _AWAY) and mode0 in (_STEADY, _AWAY)  # they share tau
    tau = tau0 + dt if (mode == mode0 or steady_or_away) else 0.0
    rate = p.delta * dt
    if mode == _REACHED:
        k = k0 - rate
    elif (mode == _STEADY and tau > p.xi_s) or (mode == _AWAY and tau > p.xi_a):
        k = k0 + rate
    elif mode == _CLOSER and tau > p.xi_c:
        k = k0 - rate
    else:
        k = k0
    k = 0.0 if k < 0.0 else k  # min(max(k, 0.0), k_max) to the bit
    k = p.k_max if p.k_max < k else k
    km = k * m
    return mode, tau, k, p.f_max if p.f_max < km else km


def aan_magnitude(k: Real, m: Real, *, f_max: Real) -> Real:
    """|f| of assist-as-needed at stiffness ``k`` and distance ``m``: one definition for the
    server's tick and a device bridge rendering the same law at its own rate."""
    return num.minimum(k * m, f_max)


@dataclass(frozen=True, slots=True)
class AanForce:
    """Assist-as-needed in force: |f| = min(k m, f_max) toward the goal, k the server's."""

    goal: Vec3
    anchor: Vec3
    k: float
    f_max: float
    th_d: float
    speed: float
    magnitude: float

    @property
    def guidance(self) -> str:
        return "assist-as-needed"

    def magnitude_at(self, m: float) -> float:
        return aan_magnitude(self.k, m, f_max=self.f_max)

    def force_at(self, point: Vec3) -> Vec3:
        return radial.toward(self.goal, point, self.magnitude_at(radial.dist(self.goal, point)))

    def potential_change(self, start: Vec3, end: Vec3) -> float:
        return radial.potential_change(self.magnitude_at, self.goal, start, end)

    def wire(self) -> dict[str, object]:
        return radial.wire(
            "assist-as-needed", self.goal, self.anchor, k=self.k, f_max=self.f_max,
            th_d=self.th_d, speed=self.speed, magnitude=self.magnitude,
        )  # fmt: skip


class AssistAsNeeded:
    name = "assist-as-needed"
    key = "aan"

    def defaults(self) -> AanParams:
        return AanParams()

    def start(self) -> AanState:
        return AanState()

    def step(self, state: AanState, ctx: Context, params: AanParams) -> tuple[AanState, Vec3, Real]:
        new, magnitude = aan_step(
            state, m=ctx.distance, t=ctx.t, dt=ctx.dt, params=params, fresh=ctx.fresh
        )
        return new, radial.toward(ctx.goal, ctx.tip, magnitude), new.k

    def in_force(self, state: AanState, ctx: Context, params: AanParams, force: Vec3) -> ForceLaw:
        return AanForce(
            goal=ctx.goal,
            anchor=ctx.tip,
            k=state.k,
            f_max=params.f_max,
            th_d=params.th_d,
            speed=radial.norm(ctx.velocity),
            magnitude=radial.norm(force),
        )

    def from_wire(self, d: dict[str, Any]) -> ForceLaw:
        return AanForce(
            goal=vec(d["goal"]),
            anchor=vec(d["anchor"]),
            k=float(d["k"]),
            f_max=float(d["f_max"]),
            th_d=float(d["th_d"]),
            speed=float(d["speed"]),
            magnitude=float(d["magnitude"]),
        )
