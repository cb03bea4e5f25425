"""The core's per-run functions compiled for a batch: one numpy call for N runs.

A batch (:mod:`app.study.batch`) would otherwise pay numpy's per-call overhead for every
operation of these functions. Here the plain scalar definitions (the very functions one run
calls) are compiled with numba and looped over the runs by a generalized ufunc, so each is one
call per tick whatever it does inside; numbers given as Python floats broadcast to every run.
Compiled without fast-math: the same IEEE operations in the same order as one run.

numba is imported only here, and only a batch imports this module; the compiled kernels are
cached on disk (``cache=True``), so a later process loads them instead of compiling.

The compiled code may evaluate both sides of a guarded division (``x / r if r > 0 else 1``)
and keep the right one, which sets the CPU's invalid or divide flag for a 0/0 it never uses;
numpy would report that as a warning, so the kernels' calls leave those two flags unreported
(their results are the scalar code's: tests/sim/test_robot.py, tests/control/test_kinematics.py).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numba.extending import register_jitable

from app.core import draws, num
from app.core import kinematics as kin

register_jitable(kin.steering_inverse_scalar)  # callable from compiled code: compiled with it
register_jitable(num.clamp_float)

_motor_error = numba.njit(cache=True)(kin.motor_error_one)

_IN, _OUT = 7, 4


@numba.guvectorize(
    [f"void({', '.join(['float64'] * _IN)}, {', '.join(['float64[:]'] * _OUT)})"],
    f"{','.join(['()'] * _IN)}->{','.join(['()'] * _OUT)}",
    cache=True,
)
def _motor_error_runs(
    d0: Any, d1: Any, d2: Any, a0: Any, a1: Any, a2: Any, eps: Any,
    o0: Any, o1: Any, o2: Any, o3: Any,
) -> None:  # fmt: skip
    o0[0], o1[0], o2[0], o3[0] = _motor_error(d0, d1, d2, a0, a1, a2, eps)


def motor_error(*args: Any) -> tuple[Any, Any, Any, Any]:
    """:func:`app.core.kinematics.motor_error_one` per run: four (N,) arrays."""
    with np.errstate(invalid="ignore", divide="ignore"):  # (see the module docstring)
        return _motor_error_runs(*args)


_GOLDEN, _M1, _M2 = draws._GOLDEN, draws._M1, draws._M2  # SplitMix64's, as draws._mix
_S11, _S27, _S30, _S31 = np.uint64(11), np.uint64(27), np.uint64(30), np.uint64(31)
_UNIT = 1.0 / 9007199254740992.0  # 2**-53


@numba.njit(cache=True)
def _uniforms(keys: Any, count: Any, k: int, out: Any) -> None:  # pragma: no cover (compiled)
    for i in range(keys.shape[0]):
        for j in range(k):
            z = keys[i] + (count[i] + np.uint64(j)) * _GOLDEN
            z = (z ^ (z >> _S30)) * _M1
            z = (z ^ (z >> _S27)) * _M2
            z = z ^ (z >> _S31)
            out[i, j] = np.float64(z >> _S11) * _UNIT


def uniforms(keys: Any, count: Any, k: int) -> Any:
    """:meth:`app.core.draws.Streams.uniforms`' numbers: (N, k) uniforms in [0, 1), draw
    ``count + j`` of each run's stream (SplitMix64's output function, as ``draws._mix``)."""
    out = np.empty((keys.shape[0], k))
    _uniforms(keys, count, k, out)
    return out
