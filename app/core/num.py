"""Numbers that are floats in one run and (N,) arrays in a batch of N runs.

The core's logic (the tick, the simulator, the simulated operator) is written once, with these
functions in place of ``if``/``min``/``math``: given Python floats they do exactly what the
plain code did (``a if c else b``, :func:`min`, :mod:`math`), so a single run's numbers are
those of the scalar code to the last bit; given (N,) numpy arrays they do the same per run
(:func:`numpy.where`, :func:`numpy.minimum`, numpy's ufuncs), so N runs advance per call.

A branch that costs something, or that draws random numbers, is guarded by :func:`any_`: in a
single run it is the plain ``if``; in a batch it runs when any run takes it, and its updates are
masked with :func:`where`.

Typing: a batch passes arrays where the annotations say ``float`` (numpy's arithmetic follows
float's). ``Real`` names the places that take both.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

Real = float  # a float in one run, an (N,) float array in a batch (see the module docstring)
Flag = bool  # a bool in one run, an (N,) bool array in a batch


def is_batch(x: object) -> bool:
    return isinstance(x, np.ndarray)


def where(c: Any, a: Any, b: Any) -> Any:
    """``a if c else b``, per run."""
    if isinstance(c, np.ndarray):
        return np.where(c, a, b)
    return a if c else b


def any_(c: Any) -> bool:
    """Whether any run has ``c`` (in one run: ``c``)."""
    if isinstance(c, np.ndarray):
        return bool(c.any())
    return bool(c)


def all_(c: Any) -> bool:
    """Whether every run has ``c`` (in one run: ``c``)."""
    if isinstance(c, np.ndarray):
        return bool(c.all())
    return bool(c)


def not_(c: Any) -> Any:
    """``not c``, per run (``~`` is wrong on a Python bool)."""
    if isinstance(c, np.ndarray):
        return np.logical_not(c)
    return not c


def minimum(a: Any, b: Any) -> Any:
    """``min(a, b)``, per run."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.minimum(a, b)
    return min(a, b)


def maximum(a: Any, b: Any) -> Any:
    """``max(a, b)``, per run."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.maximum(a, b)
    return max(a, b)


def clamp(x: Any, lo: Any, hi: Any) -> Any:
    """``max(lo, min(hi, x))``, per run (that order, as the scalar code has it)."""
    return maximum(lo, minimum(hi, x))


def sqrt(x: Any) -> Any:
    return np.sqrt(x) if isinstance(x, np.ndarray) else math.sqrt(x)


def exp(x: Any) -> Any:
    return np.exp(x) if isinstance(x, np.ndarray) else math.exp(x)


def log(x: Any) -> Any:
    return np.log(x) if isinstance(x, np.ndarray) else math.log(x)


def log2(x: Any) -> Any:
    return np.log2(x) if isinstance(x, np.ndarray) else math.log2(x)


def sin(x: Any) -> Any:
    return np.sin(x) if isinstance(x, np.ndarray) else math.sin(x)


def cos(x: Any) -> Any:
    return np.cos(x) if isinstance(x, np.ndarray) else math.cos(x)


def hypot(x: Any, y: Any) -> Any:
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        return np.hypot(x, y)
    return math.hypot(x, y)


def atan2(y: Any, x: Any) -> Any:
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        return np.arctan2(y, x)
    return math.atan2(y, x)


def copysign(x: Any, y: Any) -> Any:
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        return np.copysign(x, y)
    return math.copysign(x, y)


def isinf(x: Any) -> Any:
    return np.isinf(x) if isinstance(x, np.ndarray) else math.isinf(x)


def floor(x: Any) -> Any:
    return np.floor(x) if isinstance(x, np.ndarray) else math.floor(x)


def pick(table: Any, index: Any) -> Any:
    """``table[index]`` per run: a tuple of 3-vectors indexed by an int (one run) or by an (N,)
    int array (a batch: a 3-vector of (N,) arrays)."""
    if isinstance(index, np.ndarray):
        rows = np.asarray(table, dtype=float)[index]
        return (rows[:, 0], rows[:, 1], rows[:, 2])
    return table[index]


def dist(a: Any, b: Any) -> Any:
    """``math.dist`` of two 3-vectors, per run."""
    if any(isinstance(v, np.ndarray) for v in (*a, *b)):
        return np.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)
    return math.dist(a, b)


def where_vec(c: Any, a: Any, b: Any) -> Any:
    """:func:`where` of two 3-vectors, per component."""
    if not isinstance(c, np.ndarray):
        return a if c else b
    return (np.where(c, a[0], b[0]), np.where(c, a[1], b[1]), np.where(c, a[2], b[2]))


def where_vec_tuple(c: Any, a: Any, b: Any) -> Any:
    """:func:`where_vec` over a tuple of 3-vectors."""
    if not isinstance(c, np.ndarray):
        return a if c else b
    return tuple(where_vec(c, x, y) for x, y in zip(a, b, strict=True))


def isnan(x: Any) -> Any:
    return np.isnan(x) if isinstance(x, np.ndarray) else math.isnan(x)
