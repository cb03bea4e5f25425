"""Inverse kinematics: exact round trip, the sector rule, redistribution, proxy, psi."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.core.kinematics import (
    eversion_length,
    motor_error,
    motor_error_one,
    proxy,
    redistribute,
    steering_forward,
    steering_inverse,
)

coord = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
points = st.tuples(coord, coord)


@given(points)
@settings(max_examples=2000)
def test_round_trip_is_exact_everywhere(p: tuple[float, float]) -> None:
    back = steering_forward(steering_inverse(p))
    assert np.all(np.abs(back - np.array(p)) <= 1e-12 * max(1.0, math.hypot(*p)))


@given(points)
@settings(max_examples=2000)
def test_two_motors_active_third_zero_all_nonnegative(p: tuple[float, float]) -> None:
    s = steering_inverse(p)
    assert np.all(s >= 0.0)
    assert np.count_nonzero(s == 0.0) >= 1


def test_sectors_use_the_right_motor_pairs() -> None:
    for deg, null in ((0, 2), (59, 2), (-59, 2), (61, 0), (179, 0), (-61, 1), (-179, 1)):
        a = math.radians(deg)
        s = steering_inverse((math.cos(a), math.sin(a)))
        assert s[null] == 0.0, (deg, s)
        assert all(s[j] > 0.0 for j in range(3) if j != null), (deg, s)


def test_vectorised_over_leading_axes() -> None:
    rng = np.random.default_rng(0)
    p = rng.normal(size=(4, 5, 2))
    assert steering_inverse(p).shape == (4, 5, 3)
    np.testing.assert_allclose(steering_forward(steering_inverse(p)), p, atol=1e-12)


@given(st.tuples(coord, coord, coord), st.tuples(coord, coord, coord))
def test_redistribution_keeps_the_forward_map(t: tuple[float, ...], a: tuple[float, ...]) -> None:
    tm = steering_inverse(t[:2])
    am = steering_inverse(a[:2])
    r = redistribute(tm, am, 0.3)
    scale = max(1.0, float(np.max(np.abs(tm))))
    assert np.all(np.abs(steering_forward(r) - steering_forward(tm)) <= 1e-12 * scale)


def test_redistribution_only_when_null_motors_differ() -> None:
    t = np.array([0.2, 0.1, 0.0])
    same = np.array([0.5, 0.3, 0.0])
    other = np.array([0.0, 0.3, 0.5])
    np.testing.assert_array_equal(redistribute(t, same), t)
    np.testing.assert_allclose(redistribute(t, other), t - 0.3 * 0.2)
    assert redistribute(t, other)[2] < 0.0  # the slack side releases cable


def test_proxy_keeps_length_and_direction() -> None:
    d = np.array([0.1, -0.2, 0.6])
    a = np.array([0.0, 0.05, 0.4])
    p = proxy(d, a)
    assert math.isclose(float(np.linalg.norm(p)), float(np.linalg.norm(a)))
    np.testing.assert_allclose(np.cross(p, d), 0.0, atol=1e-15)
    assert math.isclose(float(eversion_length([3.0, 4.0, 12.0])), 13.0)


def test_motor_error_one_matches_vectorised() -> None:
    rng = np.random.default_rng(1)
    d = rng.normal(size=(500, 3))
    a = rng.normal(size=(500, 3))
    vec = motor_error(d, a, epsilon=0.3)
    sc = np.array([motor_error_one(*x, *y, 0.3) for x, y in zip(d, a, strict=True)])
    np.testing.assert_allclose(vec, sc, atol=1e-13)


def test_motor_error_eversion_term_and_zero_at_goal() -> None:
    a = np.array([0.05, 0.02, 0.5])
    assert np.allclose(motor_error(a, a), 0.0)
    d = a * 1.2
    psi = motor_error(d, a)
    assert np.allclose(psi[:3], 0.0, atol=1e-15)  # pure growth: no steering
    assert math.isclose(float(psi[3]), 0.2 * float(np.linalg.norm(a)))


@pytest.mark.usefixtures("compiled_kernels")
def test_motor_error_of_a_batch_is_each_runs_to_the_bit() -> None:
    # a batch runs the one-run function compiled per run (within the controller's step, as
    # @per_run compiles it here): the same IEEE operations in the same order, so equal bits;
    # null motors shared or not, zero lengths
    from app.core.kernel import per_run

    motor_error_runs = per_run(motor_error_one)
    rng = np.random.default_rng(2)
    d = rng.normal(size=(3, 400))
    a = rng.normal(size=(3, 400))
    a[1, :50] = 0.0  # on the s3 axis: s1 = s2 = 0 for a, often for t too
    d[:, 50:60] = 0.0
    a[:, 60:70] = 0.0
    got = motor_error_runs(*d, *a, 0.3)
    for i in range(400):
        one = motor_error_one(*d[:, i], *a[:, i], 0.3)
        assert tuple(float(g[i]) for g in got) == one
