"""The vectorised controller gives the scalar controller's numbers, run by run, with per-run
gains; the vectorised kinematics it relies on agree with the scalar twins the tick uses."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest

from app.control import batch as cb
from app.control.lowlevel import ControlGains, ControlState, control_step
from app.core.kinematics import (
    motor_error,
    motor_error_scalar,
    steering_inverse,
    steering_inverse_scalar,
)


def test_batch_gains_mirror_control_gains_field_by_field() -> None:
    assert [f.name for f in fields(ControlGains)] == list(cb.GAIN_NAMES)
    batch_fields = {f.name for f in fields(cb.BatchGains) if f.init}
    assert batch_fields == set(cb.GAIN_NAMES)  # a new gain must be added to the batch too
    g = cb.BatchGains.broadcast(3, base=ControlGains(kp_eversion=2.0), per_run={"epsilon": 0.1})
    assert g.run(2) == ControlGains(kp_eversion=2.0, epsilon=0.1)
    g = cb.BatchGains.broadcast(3, per_run={"kd_steer": [0.1, 0.2, 0.3]})
    assert [g.run(i).kd_steer for i in range(3)] == [0.1, 0.2, 0.3]


def test_steering_inverse_equals_its_scalar_twin_on_boundaries_and_at_random() -> None:
    rng = np.random.default_rng(0)
    angles = np.radians(np.arange(-180.0, 181.0, 30.0))  # every sector boundary and midpoint
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    pts = np.concatenate(
        [ring, 1e-3 * ring, [[0.0, 0.0], [-0.0, 0.0], [1.0, 0.0], [0.0, -1.0]]],
        axis=0,
    )
    pts = np.concatenate([pts, rng.normal(size=(2000, 2)) * rng.choice([1e-6, 1.0], (2000, 1))])
    vec = steering_inverse(pts)
    sc = np.array([steering_inverse_scalar(float(x), float(y)) for x, y in pts])
    np.testing.assert_array_equal(vec, sc)  # same formulas, same branches: bit for bit


def test_motor_error_agrees_with_its_scalar_twin_where_redistribution_switches() -> None:
    """Points sharing a null motor (no redistribution) and points that do not, incl. d = a."""
    rng = np.random.default_rng(2)
    a = np.concatenate(
        [
            rng.uniform([-0.3, -0.3, 0.3], [0.3, 0.3, 0.7], (1500, 3)),
            [[0.0, 0.0, 0.5], [0.1, 0.0, 0.5], [0.2, -0.1, 0.6]],
        ]
    )
    d = np.concatenate([a[:500] + rng.normal(0.0, 0.05, (500, 3)), a[500:1000], 1.2 * a[1000:]])
    for eps in (0.0, 0.3):
        vec = motor_error(d, a, epsilon=eps)
        sc = np.array(
            [motor_error_scalar(tuple(x), tuple(y), eps) for x, y in zip(d, a, strict=True)]
        )
        assert np.max(np.abs(vec - sc)) < 1e-12
    # both branches of the redistribution were compared
    t = steering_inverse(
        d[:500, :2] * (np.linalg.norm(a[:500], axis=1) / np.linalg.norm(d[:500], axis=1))[:, None]
        - a[:500, :2]
    )
    am = steering_inverse(a[:500, :2])
    shares = np.any((t == 0.0) & (am == 0.0), axis=1)
    assert 50 < shares.sum() < 450


def test_control_step_matches_the_scalar_controller_run_by_run() -> None:
    rng = np.random.default_rng(4)
    n, steps, dt = 40, 2000, 0.01
    per_run = {
        "epsilon": rng.choice([0.0, 0.15, 0.3], n),
        "kp_steer": rng.uniform(2.0, 6.0, n),
        "kd_steer": rng.uniform(0.0, 0.2, n),
        "derivative_tau_s": rng.uniform(0.01, 0.1, n),
        "kp_eversion": rng.uniform(1.0, 4.0, n),
    }
    gains = cb.BatchGains.broadcast(n, per_run=per_run)
    state = cb.BatchControlState.initial(n)
    scalar = [ControlState() for _ in range(n)]
    tip = rng.uniform([-0.2, -0.2, 0.3], [0.2, 0.2, 0.6], (n, 3))
    desired = tip.copy()
    pressure = np.full(n, 10000.0)
    worst = 0.0
    for k in range(steps):
        tip = tip + rng.normal(0.0, 0.001, (n, 3))  # a wandering, noisy tip
        if k % 100 == 0:  # a new desired point now and then; some runs at the goal exactly
            desired = tip + rng.normal(0.0, 0.05, (n, 3)) * (rng.random((n, 1)) < 0.8)
        pressure = np.clip(pressure + rng.normal(0.0, 300.0, n), 0.0, 12000.0)
        state, steer, reel, psi = cb.control_step(state, desired, tip, pressure, dt, gains=gains)
        for i in range(n):
            scalar[i], cmd, spsi = control_step(
                scalar[i],
                tuple(desired[i]),
                tuple(tip[i]),
                float(pressure[i]),
                dt,
                gains=gains.run(i),
            )
            got = (*steer[i], reel[i], *psi[i], *state.dpsi[i])
            want = (cmd.s1, cmd.s2, cmd.s3, cmd.reel, *spsi, *scalar[i].dpsi)
            worst = max(worst, max(abs(x - y) for x, y in zip(got, want, strict=True)))
    assert worst < 1e-9, worst


def test_bad_controller_input_raises_a_clear_value_error() -> None:
    gains = cb.BatchGains.broadcast(2)
    st = cb.BatchControlState.initial(2)
    d, a, p = np.zeros((2, 3)) + 0.4, np.zeros((2, 3)) + 0.3, np.full(2, 9000.0)
    with pytest.raises(ValueError, match=r"desired: need shape \(2, 3\)"):
        cb.control_step(st, np.zeros(3), a, p, 0.01, gains=gains)
    with pytest.raises(ValueError, match="desired: values must be finite"):
        cb.control_step(st, [[0.1, math.nan, 0.5], [0.0, 0.0, 0.5]], a, p, 0.01, gains=gains)
    with pytest.raises(ValueError, match="pressure"):
        cb.control_step(st, d, a, np.full(3, 9000.0), 0.01, gains=gains)
    with pytest.raises(ValueError, match="state"):
        cb.control_step(cb.BatchControlState.initial(3), d, a, p, 0.01, gains=gains)
    with pytest.raises(ValueError, match="dt"):
        cb.control_step(st, d, a, p, 0.0, gains=gains)
    with pytest.raises(ValueError, match="n: need"):
        cb.BatchGains.broadcast(0)
    with pytest.raises(ValueError, match="derivative_tau_s"):
        cb.BatchGains.broadcast(2, per_run={"derivative_tau_s": [0.03, 0.0]})
