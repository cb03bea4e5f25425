"""N independent runs of the closed loop and the simulator at once, vectorised with numpy.

Like Gymnasium's ``CartPoleVectorEnv`` beside ``CartPoleEnv``: the scalar core
(:mod:`app.sim.robot`, :mod:`app.control.lowlevel`, :mod:`app.sim.tracker`) stays the reference
and the faster choice for one run, while this twin advances N runs per numpy call, so the
per-call overhead is shared and a sweep costs well under a microsecond per run and tick. It
mirrors only

* the robot model (:func:`step`, :func:`tip_positions`: the operations of ``robot.step`` and
  ``robot.tip_position`` in the same order, same :class:`RobotParams`),
* the low-level controller (:mod:`app.control.batch`) and
* the tip tracker (:func:`sample`: 270 Hz sample-and-hold, per-run Gaussian noise drawn from one
  seeded ``numpy.random.Generator``),

so a run here agrees with the scalar code to rounding, about 1e-12 (tests/sim/test_sim_batch.py).
There is no gripper, no cube, no simulated operator, no goal selection, assistance or paradigm:
the full trials with simulated operators stay on the scalar core and the process pool
(:mod:`app.study.trial`, :mod:`app.study.engine`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.core.arrays import as_finite, check_dt, check_n
from app.core.kinematics import AXES
from app.core.vectors import Vec3
from app.sim import robot as rb
from app.sim.tracker import TrackerParams

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

# the motor axes as Python floats, the very values robot.step multiplies by
_E = tuple((float(AXES[j, 0]), float(AXES[j, 1])) for j in range(3))


@dataclass(frozen=True, slots=True)
class BatchRobotState:
    """:class:`app.sim.robot.RobotState` for N runs: (N,) arrays, and (N, 3) for q, w and tip.

    The runs step together, so they share the time ``t``.
    """

    t: float
    tilt_x: Array
    tilt_y: Array
    q: Array
    w: Array
    wrinkle: Array
    length: Array
    reel: Array
    pressure: Array
    tip: Array

    @property
    def n(self) -> int:
        return int(self.length.shape[0])

    @staticmethod
    def stack(states: Sequence[rb.RobotState]) -> BatchRobotState:
        """Scalar states (all at the same time) as one batch, run i = ``states[i]``."""
        if len(states) < 1:
            raise ValueError("states: need at least one run")
        t = states[0].t
        if any(s.t != t for s in states):
            raise ValueError("states: the runs of a batch share one time t")

        def col(name: str) -> Array:
            return np.array([getattr(s, name) for s in states], dtype=float)

        return BatchRobotState(
            t=t,
            tilt_x=col("tilt_x"),
            tilt_y=col("tilt_y"),
            q=col("q"),
            w=col("w"),
            wrinkle=col("wrinkle"),
            length=col("length"),
            reel=col("reel"),
            pressure=col("pressure"),
            tip=col("tip"),
        )

    def run(self, i: int) -> rb.RobotState:
        """Run ``i`` as a scalar state (to continue it on the scalar core, or to compare)."""

        def v3(a: Array) -> Vec3:
            return (float(a[i, 0]), float(a[i, 1]), float(a[i, 2]))

        return rb.RobotState(
            t=self.t,
            tilt_x=float(self.tilt_x[i]),
            tilt_y=float(self.tilt_y[i]),
            q=v3(self.q),
            w=v3(self.w),
            wrinkle=float(self.wrinkle[i]),
            length=float(self.length[i]),
            reel=float(self.reel[i]),
            pressure=float(self.pressure[i]),
            tip=v3(self.tip),
        )

    def check(self) -> None:
        """Raise ``ValueError`` unless every field has the batch's shape and is finite."""
        n = self.length.shape[0] if self.length.ndim == 1 else 0
        if n < 1:
            raise ValueError("state.length: need an array of shape (N,) with N >= 1")
        if not math.isfinite(self.t):
            raise ValueError("state.t: must be finite")
        for name in ("tilt_x", "tilt_y", "wrinkle", "length", "reel", "pressure"):
            as_finite(getattr(self, name), (n,), f"state.{name}")
        for name in ("q", "w", "tip"):
            as_finite(getattr(self, name), (n, 3), f"state.{name}")


def initial_states(n: int, tip: Vec3, *, params: rb.RobotParams) -> BatchRobotState:
    """``n`` runs at rest with the tip at ``tip``, as :func:`app.sim.robot.initial_state`."""
    n = check_n(n)
    s = rb.initial_state(tip, params=params)
    return BatchRobotState(
        t=s.t,
        tilt_x=np.full(n, s.tilt_x),
        tilt_y=np.full(n, s.tilt_y),
        q=np.tile(np.array(s.q), (n, 1)),
        w=np.zeros((n, 3)),
        wrinkle=np.full(n, s.wrinkle),
        length=np.full(n, s.length),
        reel=np.full(n, s.reel),
        pressure=np.full(n, s.pressure),
        tip=np.tile(np.array(s.tip), (n, 1)),
    )


def tip_positions(tilt_x: Array, tilt_y: Array, length: Array, table_z: float) -> Array:
    """:func:`app.sim.robot.tip_position` for N runs: (N, 3) tips, excess length on the table."""
    ang = np.hypot(tilt_x, tilt_y)
    tilted = ang > 1e-12
    safe = np.where(tilted, ang, 1.0)  # no division by zero for an upright body
    cx = np.where(tilted, tilt_x / safe, 1.0)
    cy = np.where(tilted, tilt_y / safe, 0.0)
    s, c = np.sin(ang), np.cos(ang)
    z = length * c
    free = z <= table_z
    reach = np.where(free, length * s, table_z * s / c + (length - table_z / c))
    out = np.empty((length.shape[0], 3))
    out[:, 0] = reach * cx
    out[:, 1] = reach * cy
    out[:, 2] = np.where(free, z, table_z)
    return out


def step(
    state: BatchRobotState,
    steer: ArrayLike,
    reel: ArrayLike,
    dt: float,
    *,
    params: rb.RobotParams,
) -> BatchRobotState:
    """Advance every run by ``dt`` under its motor command: steering velocities (N, 3) in
    rad/s and reel velocity (N,) in m/s, as :func:`app.sim.robot.step` does for one run.
    Raises ``ValueError`` on bad shapes, non-finite commands or a bad state."""
    state.check()
    n = state.n
    u = as_finite(steer, (n, 3), "steer")
    r = as_finite(reel, (n,), "reel")
    check_dt(dt)
    return step_unchecked(state, u, r, dt, params)


def step_unchecked(
    state: BatchRobotState, steer: Array, reel_cmd: Array, dt: float, p: rb.RobotParams
) -> BatchRobotState:
    """:func:`step` without the input checks (the loop's commands come from the controller)."""
    length = state.length
    tau = p.motor_tau_s + p.motor_tau_per_m * length
    wmax = (p.motor_speed_max / (1.0 + length / p.motor_speed_len_m))[:, None]
    decay = np.exp(-dt / tau)[:, None]
    u = np.maximum(-wmax, np.minimum(wmax, steer))
    o = state.w
    w = u + (o - u) * decay
    # motor travel this step (trapezoid of the velocity)
    d = (w + o) * (0.5 * dt)
    pos = np.maximum(d, 0.0)
    neg = np.maximum(-d, 0.0)
    pulled = pos[:, 0] + pos[:, 1] + pos[:, 2]
    released = neg[:, 0] + neg[:, 1] + neg[:, 2]
    wrinkle = np.where(
        released <= 1e-9,
        state.wrinkle + p.wrinkle_build * pulled,
        state.wrinkle * np.exp(-p.wrinkle_relief * released),
    )
    eff = 1.0 / (1.0 + (wrinkle / p.wrinkle_scale) ** 2)
    g = np.where(d >= 0.0, d, p.release_efficiency * d)
    g1, g2, g3 = g[:, 0], g[:, 1], g[:, 2]
    tx = state.tilt_x + eff * (g1 * _E[0][0] + g2 * _E[1][0] + g3 * _E[2][0])
    ty = state.tilt_y + eff * (g1 * _E[0][1] + g2 * _E[1][1] + g3 * _E[2][1])
    ang = np.hypot(tx, ty)
    over_tilt = ang > p.tilt_max_rad
    if over_tilt.any():
        safe = np.where(over_tilt, ang, 1.0)
        tx = np.where(over_tilt, tx * p.tilt_max_rad / safe, tx)
        ty = np.where(over_tilt, ty * p.tilt_max_rad / safe, ty)

    pressure = p.pressure_op_pa + (state.pressure - p.pressure_op_pa) * math.exp(
        -dt / p.pressure_tau_s
    )
    over = np.maximum(pressure - p.pressure_yield_pa, 0.0)
    rc = np.maximum(-p.reel_speed_max, np.minimum(p.reel_speed_max, reel_cmd))
    reel = rc + (state.reel - rc) * math.exp(-dt / p.reel_tau_s)
    free = p.growth_per_pa * over / (1.0 + length / p.growth_len_m)
    rate = np.minimum(reel + p.passive_per_pa * over, free)
    length = np.maximum(p.length_min, np.minimum(p.length_max, length + rate * dt))

    return BatchRobotState(
        t=state.t + dt,
        tilt_x=tx,
        tilt_y=ty,
        q=state.q + d,
        w=w,
        wrinkle=wrinkle,
        length=length,
        reel=reel,
        pressure=pressure,
        tip=tip_positions(tx, ty, length, p.table_z),
    )


def sample(
    last: Array,
    *,
    t0: float,
    dt: float,
    tip0: Array,
    tip1: Array,
    params: TrackerParams,
    rng: np.random.Generator,
) -> Array:
    """:func:`app.sim.tracker.sample` for N runs: the latest tracker sample in (t0, t0 + dt],
    interpolated between the true tips, with independent noise per run; ``last`` if none.
    The runs share the clock, so they sample at the same instants."""
    k1 = math.floor((t0 + dt) * params.rate_hz + 1e-9)
    if k1 <= math.floor(t0 * params.rate_hz + 1e-9):
        return last
    ts = k1 / params.rate_hz
    a = min(max((ts - t0) / dt, 0.0), 1.0)
    meas = tip0 + a * (tip1 - tip0)
    if params.noise_m > 0.0:
        meas += params.noise_m * rng.standard_normal(meas.shape)
    return meas
