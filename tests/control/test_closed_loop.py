"""The closed-loop workload: N batched runs agree with N scalar runs, reach every waypoint,
and are reproducible from their seed."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from app.control.closed_loop import BatchLoop, ScalarLoop, layout_waypoints
from app.control.lowlevel import ControlGains
from app.core.scene import Scene
from app.sim import batch as sb
from app.sim import robot as rb
from app.sim import tracker as tr
from app.sim.world import SimParams

P = rb.RobotParams()
FIELDS = ("tilt_x", "tilt_y", "q", "w", "wrinkle", "length", "reel", "pressure", "tip")
QUIET = SimParams(tracker=tr.TrackerParams(noise_m=0.0))


SWEEP = {
    "epsilon": [0.3, 0.0, 0.3, 0.15, 0.0, 0.3],
    "kp_steer": [4.0, 4.0, 3.0, 5.0, 2.5, 4.0],
    "kd_steer": [0.08, 0.08, 0.05, 0.1, 0.08, 0.0],
}


@pytest.mark.parametrize("sweep", [True, False], ids=["per-run-gains", "pull-only-for-all"])
def test_batch_loop_matches_scalar_loops(sweep: bool) -> None:
    if sweep:
        loop = BatchLoop(6, params=QUIET, per_run=SWEEP)
    else:  # one epsilon for all: the controller's one-call path
        loop = BatchLoop(6, params=QUIET, gains=ControlGains(epsilon=0.0))
    singles = [ScalarLoop(params=QUIET, gains=loop.gains.run(i)) for i in range(6)]
    assert singles[1].gains == ControlGains(epsilon=0.0)
    worst = 0.0
    for k in range(2500):
        loop.step()
        for s in singles:
            s.step()
        if k % 5 == 0:
            for i, s in enumerate(singles):
                for a, b in (
                    (loop.robot.tip[i], s.robot.tip),
                    (loop.tip[i], s.tip),
                    (loop.desired[i], s.desired),
                    (loop.control.psi[i], s.control.psi),
                    (loop.control.dpsi[i], s.control.dpsi),
                ):
                    worst = max(worst, float(np.max(np.abs(np.subtract(a, b)))))
                assert (loop.target[i], loop.visits[i]) == (s.target, s.visits)
    assert worst < 1e-9, worst
    assert min(loop.visits) >= 2  # the runs did move through waypoints
    if sweep:
        assert loop.robot.wrinkle[1] > 10 * loop.robot.wrinkle[0]  # pull-only wrinkles
    else:
        assert min(loop.robot.wrinkle) > 0.1


EXTRA = np.array([(0.2, 0.2, 0.6), (-0.25, 0.1, 0.66)])


@pytest.mark.parametrize("batched", [True, False], ids=["batch", "scalar"])
def test_closed_loop_visits_every_layout_point_within_5_mm(batched: bool) -> None:
    """Each switch happens with the true tip within 5 mm of the waypoint; every run visits all."""
    scene = Scene()
    waypoints = np.concatenate([layout_waypoints(scene), EXTRA])
    n = 32 if batched else 1
    errors: list[float] = []
    if batched:
        loop = BatchLoop(n, scene=scene, waypoints=waypoints)
        loop.reset(seed=11)
        for _ in range(6000):
            old = loop.target.copy()
            loop.step()
            moved = loop.target != old
            if moved.any():
                d = loop.robot.tip[moved] - waypoints[old[moved]]
                errors += list(np.linalg.norm(d, axis=1))
            if loop.visits.min() >= len(waypoints):
                break
        visits = loop.visits
    else:
        one = ScalarLoop(scene=scene, waypoints=[tuple(p) for p in waypoints])
        one.reset(seed=11)
        for _ in range(6000):
            old_target = one.target
            one.step()
            if one.target != old_target:
                errors.append(math.dist(one.robot.tip, tuple(waypoints[old_target])))
            if one.visits >= len(waypoints):
                break
        visits = np.array([one.visits])
    assert np.all(visits >= len(waypoints)), visits
    assert len(errors) >= n * len(waypoints)
    assert max(errors) < 0.005, f"{1000 * max(errors):.2f} mm"


def test_same_seed_same_arrays_to_the_last_bit_and_the_seed_matters() -> None:
    def run(seed: int) -> dict[str, np.ndarray]:
        loop = BatchLoop(64, per_run={"epsilon": np.linspace(0.0, 0.4, 64)})
        loop.reset(seed=seed)
        loop.run(1.0)
        out = {name: np.array(getattr(loop.robot, name)) for name in FIELDS}
        return {**out, "meas": loop.tip, "desired": loop.desired, "visits": loop.visits}

    a, b, c = run(5), run(5), run(6)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert not np.array_equal(a["meas"], c["meas"])
    assert not np.array_equal(a["tip"], c["tip"])  # the noise reaches the closed loop
    # within one batch the runs differ too (each draws its own noise)
    same_eps = BatchLoop(2)
    same_eps.reset(seed=5)
    same_eps.run(1.0)
    assert not np.array_equal(same_eps.robot.tip[0], same_eps.robot.tip[1])


def test_reset_replays_the_same_runs() -> None:
    loop = BatchLoop(8)
    loop.reset(seed=2)
    loop.run(2.0)
    first = loop.robot.tip.copy()
    loop.reset(seed=2)
    assert loop.t == 0.0 and not loop.visits.any()
    loop.run(2.0)
    np.testing.assert_array_equal(loop.robot.tip, first)


def test_bad_input_raises_a_clear_value_error() -> None:
    states = sb.initial_states(4, (0.0, 0.0, 0.45), params=P)
    good_steer, good_reel = np.zeros((4, 3)), np.zeros(4)
    for n in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="n: need"):
            BatchLoop(n)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="n: need"):
            sb.initial_states(n, (0.0, 0.0, 0.45), params=P)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"steer: need shape \(4, 3\)"):
        sb.step(states, np.zeros((4, 2)), good_reel, 0.01, params=P)
    with pytest.raises(ValueError, match=r"reel: need shape \(4,\)"):
        sb.step(states, good_steer, np.zeros((3,)), 0.01, params=P)
    with pytest.raises(ValueError, match="steer: values must be finite"):
        sb.step(states, np.full((4, 3), np.nan), good_reel, 0.01, params=P)
    with pytest.raises(ValueError, match="reel: values must be finite"):
        sb.step(states, good_steer, np.array([0.0, np.inf, 0.0, 0.0]), 0.01, params=P)
    for dt in (0.0, -0.01, math.nan):
        with pytest.raises(ValueError, match="dt: need"):
            sb.step(states, good_steer, good_reel, dt, params=P)
    broken = replace(states, tip=np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"state\.tip"):
        sb.step(broken, good_steer, good_reel, 0.01, params=P)
    with pytest.raises(ValueError, match="share one time"):
        sb.BatchRobotState.stack([states.run(0), replace(states.run(1), t=0.5)])
    for wp in (np.zeros((0, 3)), np.zeros((2, 2)), [[0.0, math.nan, 0.5]]):
        with pytest.raises(ValueError, match="waypoints"):
            BatchLoop(2, waypoints=wp)
    with pytest.raises(ValueError, match="tolerance"):
        BatchLoop(2, tolerance=0.0)
    with pytest.raises(ValueError, match="unknown gains"):
        BatchLoop(2, per_run={"kp_steering": [1.0, 2.0]})
    with pytest.raises(ValueError, match=r"epsilon.*shape \(2,\)"):
        BatchLoop(2, per_run={"epsilon": [0.1, 0.2, 0.3]})
    with pytest.raises(ValueError, match="finite"):
        BatchLoop(2, per_run={"kd_steer": [0.1, math.nan]})
