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

What drives the runs (:class:`BatchLoop`, and its one-run scalar twin :class:`ScalarLoop`): each
run's desired tip moves at a bounded speed (the autonomy's 0.1 m/s) through the task layout's
points in task order, moving on to the next one when the measured tip is within a tolerance.
Runs differ by their tracker noise and, optionally, by per-run controller gains.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.control import batch as cb
from app.control.kinematics import AXES
from app.control.lowlevel import ControlGains, ControlState, control_step
from app.sim import robot as rb
from app.sim.scene import Scene
from app.sim.tracker import TrackerParams
from app.sim.tracker import sample as sample_scalar
from app.sim.world import SimParams

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
Vec3 = tuple[float, float, float]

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
            cb.as_finite(getattr(self, name), (n,), f"state.{name}")
        for name in ("q", "w", "tip"):
            cb.as_finite(getattr(self, name), (n, 3), f"state.{name}")


def initial_states(n: int, tip: Vec3, *, params: rb.RobotParams) -> BatchRobotState:
    """``n`` runs at rest with the tip at ``tip``, as :func:`app.sim.robot.initial_state`."""
    n = cb.check_n(n)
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
    u = cb.as_finite(steer, (n, 3), "steer")
    r = cb.as_finite(reel, (n,), "reel")
    cb.check_dt(dt)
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


def layout_waypoints(scene: Scene) -> Array:
    """The task layout in task order, (W, 3): item 1's grasp point, target 1's place point,
    item 2, target 2, ..., then back to the start pose; the loops cycle through them."""
    points: list[Vec3] = []
    for i in range(len(scene.items)):
        points += [scene.item_grasp_point(i), scene.target_place_point(i)]
    points.append(scene.start_tip)
    return np.array(points, dtype=float)


class BatchLoop:
    """N closed loops (controller, robot, tracker) through the same waypoints, stepped at once.

    Gymnasium-style: :meth:`reset` with a seed, then :meth:`step`; the same seed gives the same
    arrays to the last bit. Read the runs from the attributes: ``robot`` (a
    :class:`BatchRobotState`, true tips in ``robot.tip``), ``tip`` (the measured tips, (N, 3)),
    ``desired`` (N, 3), ``target`` (index of each run's current waypoint) and ``visits`` (how
    many waypoints each run has reached). ``per_run`` sets controller gains per run for sweeps,
    e.g. ``{"epsilon": values}``. Parameters are keyword-only; the scene sets the table height,
    the start pose and (unless ``waypoints`` is given) the waypoints.
    """

    def __init__(
        self,
        n: int,
        *,
        scene: Scene | None = None,
        params: SimParams | None = None,
        gains: ControlGains | None = None,
        per_run: Mapping[str, ArrayLike] | None = None,
        waypoints: ArrayLike | None = None,
        speed: float = 0.10,
        tolerance: float = 0.003,
        dt: float = 0.01,
    ) -> None:
        self.n = cb.check_n(n)
        self.scene = scene or Scene()
        sim = params or SimParams()
        self.robot_params = replace(sim.robot, table_z=self.scene.table_z)
        self.tracker_params = sim.tracker
        self.gains = cb.BatchGains.broadcast(self.n, base=gains, per_run=per_run)
        wp = layout_waypoints(self.scene) if waypoints is None else np.asarray(waypoints, float)
        if wp.ndim != 2 or wp.shape[0] < 1 or wp.shape[1] != 3 or not np.all(np.isfinite(wp)):
            raise ValueError(
                f"waypoints: need finite points of shape (W, 3), W >= 1, got {wp.shape}"
            )
        self.waypoints = wp.copy()
        _check_positive(speed=speed, tolerance=tolerance)
        cb.check_dt(dt)
        self.dt, self.speed, self.tolerance = float(dt), float(speed), float(tolerance)
        self.reset(seed=0)

    def reset(self, *, seed: int | None = None) -> None:
        """All runs at rest at the scene's start pose, heading for the first waypoint."""
        self._rng = np.random.default_rng(seed)
        self.robot = initial_states(self.n, self.scene.start_tip, params=self.robot_params)
        self.control = cb.BatchControlState.initial(self.n)
        self.tip = self.robot.tip.copy()
        self.desired = self.robot.tip.copy()
        self.target: IntArray = np.zeros(self.n, dtype=np.int64)
        self.visits: IntArray = np.zeros(self.n, dtype=np.int64)
        self._goal = np.tile(self.waypoints[0], (self.n, 1))

    @property
    def t(self) -> float:
        return self.robot.t

    def step(self) -> None:
        """One control period of every run: control, robot, tracker, then the desired points."""
        dt = self.dt
        self.control, steer, reel, _ = cb.step_unchecked(
            self.control, self.desired, self.tip, self.robot.pressure, dt, self.gains
        )
        before = self.robot
        self.robot = step_unchecked(before, steer, reel, dt, self.robot_params)
        self.tip = sample(
            self.tip,
            t0=before.t,
            dt=dt,
            tip0=before.tip,
            tip1=self.robot.tip,
            params=self.tracker_params,
            rng=self._rng,
        )
        e = self.tip - self._goal
        near = e[:, 0] ** 2 + e[:, 1] ** 2 + e[:, 2] ** 2 <= self.tolerance**2
        if near.any():
            self.visits += near
            self.target = np.where(near, (self.target + 1) % len(self.waypoints), self.target)
            self._goal = self.waypoints[self.target]
        self.desired = _toward(self.desired, self._goal, self.speed * dt)

    def run(self, seconds: float) -> None:
        """Step for ``seconds`` of simulated time."""
        for _ in range(round(seconds / self.dt)):
            self.step()


def _toward(d: Array, goal: Array, max_step: float) -> Array:
    """Each desired point toward its goal by at most ``max_step``: steering (x, y) and eversion
    (z) bounded separately, as the autonomy's command (app.control.paradigms.autonomy_step)."""
    dx = goal[:, 0] - d[:, 0]
    dy = goal[:, 1] - d[:, 1]
    dz = np.maximum(-max_step, np.minimum(max_step, goal[:, 2] - d[:, 2]))
    n = np.hypot(dx, dy)
    s = np.where(n <= max_step, 1.0, max_step / np.maximum(n, max_step))
    out = np.empty_like(d)
    out[:, 0] = d[:, 0] + s * dx
    out[:, 1] = d[:, 1] + s * dy
    out[:, 2] = d[:, 2] + dz
    return out


class ScalarLoop:
    """One run of :class:`BatchLoop`'s workload on the scalar core (``robot.step``,
    ``control_step``, ``tracker.sample``): the reference the batch is held to, and the
    one-run figure of the benchmark. Same attributes, as tuples and ints."""

    def __init__(
        self,
        *,
        scene: Scene | None = None,
        params: SimParams | None = None,
        gains: ControlGains | None = None,
        waypoints: Sequence[Vec3] | None = None,
        speed: float = 0.10,
        tolerance: float = 0.003,
        dt: float = 0.01,
    ) -> None:
        self.scene = scene or Scene()
        sim = params or SimParams()
        self.robot_params = replace(sim.robot, table_z=self.scene.table_z)
        self.tracker_params = sim.tracker
        self.gains = gains or ControlGains()
        pts = layout_waypoints(self.scene) if waypoints is None else np.asarray(waypoints, float)
        self.waypoints: list[Vec3] = [(float(x), float(y), float(z)) for x, y, z in pts]
        if not self.waypoints:
            raise ValueError("waypoints: need at least one point")
        _check_positive(speed=speed, tolerance=tolerance)
        cb.check_dt(dt)
        self.dt, self.speed, self.tolerance = float(dt), float(speed), float(tolerance)
        self.reset(seed=0)

    def reset(self, *, seed: int | None = None) -> None:
        self._rng = random.Random(seed)
        self.robot = rb.initial_state(self.scene.start_tip, params=self.robot_params)
        self.control = ControlState()
        self.tip: Vec3 = self.robot.tip
        self.desired: Vec3 = self.robot.tip
        self.target = 0
        self.visits = 0

    @property
    def t(self) -> float:
        return self.robot.t

    def step(self) -> None:
        dt = self.dt
        self.control, cmd, _ = control_step(
            self.control, self.desired, self.tip, self.robot.pressure, dt, gains=self.gains
        )
        before = self.robot
        self.robot = rb.step(before, cmd, dt, params=self.robot_params)
        self.tip = sample_scalar(
            self.tip,
            t0=before.t,
            dt=dt,
            tip0=before.tip,
            tip1=self.robot.tip,
            params=self.tracker_params,
            rng=self._rng,
        )
        goal = self.waypoints[self.target]
        ex, ey, ez = self.tip[0] - goal[0], self.tip[1] - goal[1], self.tip[2] - goal[2]
        if ex**2 + ey**2 + ez**2 <= self.tolerance**2:
            self.visits += 1
            self.target = (self.target + 1) % len(self.waypoints)
            goal = self.waypoints[self.target]
        m = self.speed * dt
        d = self.desired
        dx, dy = goal[0] - d[0], goal[1] - d[1]
        dz = max(-m, min(m, goal[2] - d[2]))
        n = math.hypot(dx, dy)
        s = 1.0 if n <= m else m / max(n, m)
        self.desired = (d[0] + s * dx, d[1] + s * dy, d[2] + dz)

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / self.dt)):
            self.step()


def _check_positive(**values: float) -> None:
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name}: need a finite value > 0, got {value!r}")
