"""Argument checks shared by the vectorised core (:mod:`app.sim.batch`, :mod:`app.control.batch`):
each says which argument is wrong and what it must be."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def check_n(n: int) -> int:
    """``n`` as an int, or ``ValueError`` unless it is an integer >= 1."""
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"n: need an integer number of runs >= 1, got {n!r}")
    return int(n)


def check_dt(dt: float) -> None:
    """``ValueError`` unless ``dt`` is a finite period > 0."""
    if not (isinstance(dt, float | int) and math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt: need a finite period > 0 s, got {dt!r}")


def as_finite(value: ArrayLike, shape: tuple[int, ...], name: str) -> Array:
    """``value`` as a float array of ``shape``, or ``ValueError`` naming it (shape, NaN, inf)."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name}: need shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: values must be finite (got NaN or inf)")
    return arr
