"""The controller's per-run functions compiled for a batch (as :mod:`app.core.kernels`)."""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numba.extending import register_jitable

from app.control import assistance as assist
from app.control import lowlevel as ll
from app.core import kernels as _core  # noqa: F401  (registers the kinematics' helpers)
from app.core import kinematics as kin

register_jitable(kin.motor_error_one)
register_jitable(assist.mode_of)

_control = numba.njit(cache=True)(ll.control_one)
_aan = numba.njit(cache=True)(assist.aan_one)

_IN, _OUT = 24, 11


@numba.guvectorize(
    [f"void({', '.join(['float64'] * _IN)}, {', '.join(['float64[:]'] * _OUT)})"],
    f"{','.join(['()'] * _IN)}->{','.join(['()'] * _OUT)}",
    cache=True,
)
def _control_runs(
    a0: Any, a1: Any, a2: Any, a3: Any, a4: Any, a5: Any, a6: Any, a7: Any, a8: Any,
    a9: Any, a10: Any, a11: Any, a12: Any, a13: Any, a14: Any, a15: Any, a16: Any, a17: Any,
    a18: Any, a19: Any, a20: Any, a21: Any, a22: Any, a23: Any,
    o0: Any, o1: Any, o2: Any, o3: Any, o4: Any, o5: Any, o6: Any, o7: Any, o8: Any, o9: Any,
    o10: Any,
) -> None:  # fmt: skip
    r = _control(
        a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14, a15, a16, a17, a18,
        a19, a20, a21, a22, a23,
    )  # fmt: skip
    o0[0], o1[0], o2[0], o3[0], o4[0], o5[0] = r[0], r[1], r[2], r[3], r[4], r[5]
    o6[0], o7[0], o8[0], o9[0], o10[0] = r[6], r[7], r[8], r[9], r[10]


def control(*args: Any) -> tuple[Any, ...]:
    """:func:`app.control.lowlevel.control_one` per run: eleven (N,) arrays."""
    with np.errstate(invalid="ignore", divide="ignore"):  # (app.core.kernels: compiled guards)
        return _control_runs(*args)


_AAN_IN, _AAN_OUT = 16, 4


@numba.guvectorize(
    [f"void({', '.join(['float64'] * _AAN_IN)}, {', '.join(['float64[:]'] * _AAN_OUT)})"],
    f"{','.join(['()'] * _AAN_IN)}->{','.join(['()'] * _AAN_OUT)}",
    cache=True,
)
def _aan_runs(
    a0: Any, a1: Any, a2: Any, a3: Any, a4: Any, a5: Any, a6: Any, a7: Any, a8: Any,
    a9: Any, a10: Any, a11: Any, a12: Any, a13: Any, a14: Any, a15: Any,
    o0: Any, o1: Any, o2: Any, o3: Any,
) -> None:  # fmt: skip
    o0[0], o1[0], o2[0], o3[0] = _aan(
        a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14, a15
    )


def aan(*args: Any) -> tuple[Any, ...]:
    """:func:`app.control.assistance.aan_one` per run: four (N,) arrays (the mode's place as a
    float)."""
    with np.errstate(invalid="ignore", divide="ignore"):  # (app.core.kernels: compiled guards)
        return _aan_runs(*args)
