"""The closed-loop workload of the vectorised core: N runs of controller, robot and tracker.

What drives the runs (:class:`BatchLoop`, and its one-run scalar twin :class:`ScalarLoop`): each
run's desired tip moves at a bounded speed (the autonomy's 0.1 m/s) through the task layout's
points in task order, moving on to the next one when the measured tip is within a tolerance.
Runs differ by their tracker noise and, optionally, by per-run controller gains.

:class:`BatchLoop` steps the N runs with :mod:`app.control.batch` and :mod:`app.sim.batch`
per numpy call; :class:`ScalarLoop` is the same workload for one run on the scalar core
(:func:`~app.control.lowlevel.control_step`, :func:`~app.sim.robot.step`,
:func:`~app.sim.tracker.sample`), the reference the batch is held to.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.control import batch as cb
from app.control.lowlevel import ControlGains, ControlState, control_step
from app.core.arrays import check_dt, check_n
from app.core.scene import Scene
from app.core.vectors import Vec3
from app.sim import robot as rb
from app.sim.batch import initial_states, sample, step_unchecked
from app.sim.tracker import sample as sample_scalar
from app.sim.world import SimParams

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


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
        self.n = check_n(n)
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
        check_dt(dt)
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
        check_dt(dt)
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
