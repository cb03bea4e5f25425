"""The low-level controller for N independent runs at once: the twin of
:func:`app.control.lowlevel.control_step` over numpy arrays of shape (N,) and (N, 3).

The scalar controller is the faster one for a single run (numpy's per-call overhead dominates a
3-vector), and it stays the reference; this twin amortises that overhead over many runs for
headless sweeps. It performs the scalar code's operations in the same order, so the two agree
to rounding (tests/control/test_control_batch.py). The gains may differ per run (parameter
sweeps). Not compiled by ``make accel``: it is numpy code, and no compiled module imports it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.control.lowlevel import ControlGains
from app.core.arrays import as_finite, check_dt, check_n
from app.core.kinematics import motor_error

Array = NDArray[np.float64]
Index = NDArray[np.intp]

GAIN_NAMES = tuple(f.name for f in fields(ControlGains))


@dataclass(frozen=True, slots=True, kw_only=True)
class BatchGains:
    """:class:`ControlGains` with one value per run: every field is an (N,) array.

    Build it with :meth:`broadcast`; :meth:`run` gives run ``i``'s scalar gains back, so any run
    of a sweep can be replayed on the scalar core.
    """

    kp_steer: Array
    kd_steer: Array
    length_ref_m: Array
    derivative_tau_s: Array
    kp_eversion: Array
    ff_passive_per_pa: Array
    pressure_yield_pa: Array
    epsilon: Array
    # runs grouped by epsilon: motor_error takes one epsilon per call (a float in compiled code)
    epsilon_groups: tuple[tuple[float, Index | None], ...] = field(
        init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        n = self.kp_steer.shape[0] if self.kp_steer.ndim == 1 else 0
        for name in GAIN_NAMES:
            value = getattr(self, name)
            if not isinstance(value, np.ndarray) or value.shape != (n,) or n < 1:
                raise ValueError(f"gains.{name}: need an array of shape (N,) with N >= 1")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"gains.{name}: values must be finite")
        if np.any(self.length_ref_m <= 0.0) or np.any(self.derivative_tau_s <= 0.0):
            raise ValueError("gains.length_ref_m and gains.derivative_tau_s must be > 0")
        levels = np.unique(self.epsilon)
        groups: tuple[tuple[float, Index | None], ...]
        if levels.size == 1:
            groups = ((float(levels[0]), None),)
        else:
            groups = tuple((float(v), np.flatnonzero(self.epsilon == v)) for v in levels)
        object.__setattr__(self, "epsilon_groups", groups)

    @property
    def n(self) -> int:
        return int(self.kp_steer.shape[0])

    @classmethod
    def broadcast(
        cls,
        n: int,
        *,
        base: ControlGains | None = None,
        per_run: Mapping[str, ArrayLike] | None = None,
    ) -> BatchGains:
        """``n`` runs with ``base`` gains, except the fields in ``per_run`` (one value per run,
        or one value for all), e.g. ``per_run={"epsilon": np.linspace(0.0, 0.5, n)}``."""
        n = check_n(n)
        base = base or ControlGains()
        per_run = dict(per_run or {})
        unknown = set(per_run) - set(GAIN_NAMES)
        if unknown:
            raise ValueError(f"per_run: unknown gains {sorted(unknown)}; known: {GAIN_NAMES}")
        values: dict[str, Array] = {}
        for name in GAIN_NAMES:
            raw = np.asarray(per_run.get(name, getattr(base, name)), dtype=float)
            if raw.ndim == 0:
                raw = np.full(n, float(raw))
            if raw.shape != (n,):
                raise ValueError(f"per_run[{name!r}]: need shape ({n},), got {raw.shape}")
            values[name] = raw.copy()
        return cls(**values)

    def run(self, i: int) -> ControlGains:
        """The scalar gains of run ``i``."""
        return ControlGains(**{name: float(getattr(self, name)[i]) for name in GAIN_NAMES})


@dataclass(frozen=True, slots=True)
class BatchControlState:
    """:class:`app.control.lowlevel.ControlState` for N runs: psi (N, 4), its filtered rate
    dpsi (N, 3); the runs step together, so one ``primed`` flag serves them all."""

    psi: Array
    dpsi: Array
    primed: bool = False

    @staticmethod
    def initial(n: int) -> BatchControlState:
        n = check_n(n)
        return BatchControlState(np.zeros((n, 4)), np.zeros((n, 3)), False)


def control_step(
    state: BatchControlState,
    desired: ArrayLike,
    tip: ArrayLike,
    pressure: ArrayLike,
    dt: float,
    *,
    gains: BatchGains,
) -> tuple[BatchControlState, Array, Array, Array]:
    """One control period for every run: the new state, the steering motor velocities (N, 3),
    the reel velocity (N,) and the error psi (N, 4). Raises ``ValueError`` on bad shapes or
    non-finite inputs (a NaN would otherwise spread silently through the whole batch)."""
    n = gains.n
    d = as_finite(desired, (n, 3), "desired")
    a = as_finite(tip, (n, 3), "tip")
    p = as_finite(pressure, (n,), "pressure")
    if state.psi.shape != (n, 4) or state.dpsi.shape != (n, 3):
        raise ValueError(f"state: need psi of shape ({n}, 4) and dpsi of shape ({n}, 3)")
    check_dt(dt)
    return step_unchecked(state, d, a, p, dt, gains)


def step_unchecked(
    state: BatchControlState, d: Array, a: Array, pressure: Array, dt: float, gains: BatchGains
) -> tuple[BatchControlState, Array, Array, Array]:
    """:func:`control_step` without the input checks, for loops whose inputs are known good."""
    psi = _motor_error(d, a, gains)
    length = np.sqrt(a[:, 0] ** 2 + a[:, 1] ** 2 + a[:, 2] ** 2)
    scale = length / gains.length_ref_m
    if state.primed:
        k = 1.0 - np.exp(-dt / gains.derivative_tau_s)
        inv = 1.0 / dt
        q0 = state.dpsi
        dpsi = q0 + k[:, None] * ((psi[:, :3] - state.psi[:, :3]) * inv - q0)
    else:
        dpsi = np.zeros_like(state.dpsi)
    kp = gains.kp_steer * scale
    kd = gains.kd_steer * scale
    over = np.maximum(pressure - gains.pressure_yield_pa, 0.0)
    steer = kp[:, None] * psi[:, :3] + kd[:, None] * dpsi
    reel = gains.kp_eversion * psi[:, 3] - gains.ff_passive_per_pa * over
    return BatchControlState(psi, dpsi, True), steer, reel, psi


def _motor_error(d: Array, a: Array, gains: BatchGains) -> Array:
    groups = gains.epsilon_groups
    if len(groups) == 1:
        return motor_error(d, a, epsilon=groups[0][0])
    psi = np.empty((d.shape[0], 4))
    for eps, idx in groups:
        psi[idx] = motor_error(d[idx], a[idx], epsilon=eps)
    return psi
