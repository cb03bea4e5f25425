"""The vectorised core: the same numbers as the scalar robot, tracker and closed loop, seeded
determinism, the layout reached within 5 mm, and clear errors on bad input."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np
import pytest

from app.core.messages import MotorCommand
from app.sim import batch as sb
from app.sim import robot as rb
from app.sim import tracker as tr
from app.sim.world import SimParams

P = rb.RobotParams()
QUIET = SimParams(tracker=tr.TrackerParams(noise_m=0.0))
FIELDS = ("tilt_x", "tilt_y", "q", "w", "wrinkle", "length", "reel", "pressure", "tip")


def random_states(n: int, rng: random.Random) -> list[rb.RobotState]:
    """Rest states at random tips, then stirred: moving motors, wrinkles, reel, low pressure."""
    out = []
    for _ in range(n):
        tip = (rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(0.2, 0.65))
        s = rb.initial_state(tip, params=P)
        out.append(
            replace(
                s,
                w=(rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3)),
                wrinkle=rng.choice((0.0, rng.uniform(0.0, 0.4))),
                reel=rng.uniform(-0.05, 0.05),
                pressure=rng.uniform(3000.0, 10000.0),
            )
        )
    return out


def command(kind: str, rng: random.Random) -> tuple[float, float, float]:
    if kind == "pull":  # pull only: the fabric wrinkles
        return (rng.uniform(0.0, 1.2), rng.uniform(0.0, 1.2), rng.uniform(0.0, 1.2))
    if kind == "release":
        return (rng.uniform(-1.2, 0.0), rng.uniform(-1.2, 0.0), rng.uniform(-1.2, 0.0))
    if kind == "hold":
        return (0.0, 0.0, 0.0)
    return (rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2))


def test_robot_step_matches_the_scalar_model_in_every_regime() -> None:
    rng = random.Random(7)
    n, steps, dt = 48, 3000, 0.01
    scalar = random_states(n, rng)
    batch = sb.BatchRobotState.stack(scalar)
    # a third of the runs keep growing (length limit, table contact), a third keep retracting
    bias = [(0.2, 0.2), (-0.2, -0.2), (-0.2, 0.2)] * (n // 3)
    kinds = ["mixed"] * n
    steer = [(0.0, 0.0, 0.0)] * n
    reel = [0.0] * n
    worst = 0.0
    seen = {"contact": 0, "length_max": 0, "length_min": 0, "tilt_max": 0, "relief": 0}
    wrinkled = 0.0
    for k in range(steps):
        if k % 50 == 0:
            for i in range(n):
                kinds[i] = rng.choice(("pull", "release", "mixed", "mixed", "hold"))
                steer[i] = command(kinds[i], rng)
                reel[i] = rng.uniform(*bias[i])
        batch = sb.step(batch, np.array(steer), np.array(reel), dt, params=P)
        for i in range(n):
            before = scalar[i]
            cmd = MotorCommand(*steer[i], reel[i])
            scalar[i] = s = rb.step(before, cmd, dt, params=P)
            seen["contact"] += s.tip[2] == P.table_z
            seen["length_max"] += s.length == P.length_max
            seen["length_min"] += s.length == P.length_min
            seen["tilt_max"] += math.hypot(s.tilt_x, s.tilt_y) >= P.tilt_max_rad - 1e-12
            seen["relief"] += s.wrinkle < before.wrinkle
            wrinkled = max(wrinkled, s.wrinkle)
        if k % 10 == 0 or k == steps - 1:
            for i in range(n):
                got, want = batch.run(i), scalar[i]
                assert got.t == want.t
                for name in FIELDS:
                    diff = np.max(np.abs(np.subtract(getattr(got, name), getattr(want, name))))
                    worst = max(worst, float(diff))
    assert worst < 1e-9, worst
    # the comparison covered every regime of the model
    assert all(v > 0 for v in seen.values()), seen
    assert wrinkled > 0.3


def test_tip_positions_match_the_scalar_function_on_and_off_the_table() -> None:
    rng = np.random.default_rng(3)
    tx = np.concatenate([rng.uniform(-0.9, 0.9, 500), [0.0, 1e-13, 0.0]])
    ty = np.concatenate([rng.uniform(-0.9, 0.9, 500), [0.0, 0.0, -0.4]])
    length = np.concatenate([rng.uniform(0.15, 1.1, 500), [0.5, 0.9, 1.1]])
    got = sb.tip_positions(tx, ty, length, 0.7)
    want = np.array([rb.tip_position(*v, 0.7) for v in zip(tx, ty, length, strict=True)])
    assert np.max(np.abs(got - want)) < 1e-14
    on_table = want[:, 2] == 0.7
    assert 50 < on_table.sum() < 450  # both branches are exercised
    assert np.array_equal(got[:, 2] == 0.7, on_table)


@pytest.mark.parametrize("dt", [0.01, 0.001])
def test_tracker_holds_and_interpolates_like_the_scalar_one(dt: float) -> None:
    params = tr.TrackerParams(noise_m=0.0)
    rng = np.random.default_rng(0)
    srng = random.Random(0)
    last = np.zeros((3, 3))
    slast = [(0.0, 0.0, 0.0)] * 3
    t = 0.0
    holds = 0
    for k in range(300):
        tip0 = np.array([[k, 2 * k, 3 * k]] * 3, dtype=float) * np.array([[1.0], [-1.0], [0.5]])
        tip1 = tip0 + 1.0
        new = sb.sample(last, t0=t, dt=dt, tip0=tip0, tip1=tip1, params=params, rng=rng)
        holds += new is last
        for i in range(3):
            slast[i] = tr.sample(
                slast[i],
                t0=t,
                dt=dt,
                tip0=tuple(tip0[i]),
                tip1=tuple(tip1[i]),
                params=params,
                rng=srng,
            )
        np.testing.assert_array_equal(new, np.array(slast))
        last, t = new, t + dt
    if dt == 0.01:
        assert holds == 0  # 270 Hz: a fresh sample every 10 ms tick
    else:
        assert 200 < holds < 230  # at 1 kHz, 73 % of the ticks see the previous sample again


def test_tracker_noise_is_independent_per_run_at_the_configured_level() -> None:
    params = tr.TrackerParams()
    rng = np.random.default_rng(1)
    tip = np.zeros((2000, 3))
    draws = []
    for k in range(20):
        draws.append(
            sb.sample(tip, t0=0.01 * k, dt=0.01, tip0=tip, tip1=tip, params=params, rng=rng)
        )
    noise = np.array(draws)
    assert abs(float(noise.std()) - params.noise_m) < 2e-5
    assert abs(float(noise.mean())) < 2e-5
    corr = np.corrcoef(noise[:, :, 0].T)  # run against run
    assert np.max(np.abs(corr - np.eye(2000))) < 0.95  # no two runs share their noise
