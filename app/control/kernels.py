"""The controller's per-run functions compiled for a batch (as :mod:`app.core.kernels`)."""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numba.extending import register_jitable

from app.control import assistance as assist
from app.control import goals, mapping, paradigms
from app.control import lowlevel as ll
from app.control import tick as tk
from app.core import kernels as _core  # noqa: F401  (registers the kinematics' helpers)
from app.core import kinematics as kin

register_jitable(kin.motor_error_one)
register_jitable(assist.mode_of)
for _f in (mapping.robot_axis, paradigms.approach, paradigms.mix):
    register_jitable(_f)
register_jitable(paradigms.autonomy_one)
register_jitable(tk._in_workspace)
register_jitable(goals.lift_goal_one)

_control = numba.njit(cache=True)(ll.control_one)
_aan = numba.njit(cache=True)(assist.aan_one)
_command = numba.njit(cache=True)(tk.command_one)
_velocity = numba.njit(cache=True)(tk.velocity_one)
_goal = numba.njit(cache=True)(goals.goal_one)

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


@numba.guvectorize(
    [f"void({', '.join(['float64'] * 12)}, {', '.join(['float64[:]'] * 3)})"],
    f"{','.join(['()'] * 12)}->(),(),()",
    cache=True,
)
def _velocity_runs(
    a0: Any, a1: Any, a2: Any, a3: Any, a4: Any, a5: Any, a6: Any, a7: Any, a8: Any,
    a9: Any, a10: Any, a11: Any, o0: Any, o1: Any, o2: Any,
) -> None:  # fmt: skip
    o0[0], o1[0], o2[0] = _velocity(a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11)


def velocity(*args: Any) -> tuple[Any, Any, Any]:
    """:func:`app.control.tick.velocity_one` per run: three (N,) arrays."""
    with np.errstate(invalid="ignore", divide="ignore"):  # (app.core.kernels: compiled guards)
        return _velocity_runs(*args)


_CMD_IN, _CMD_OUT = 47, 16  # (a ufunc takes at most 64 operands)


@numba.guvectorize(
    [f"void({', '.join(['float64'] * _CMD_IN)}, {', '.join(['float64[:]'] * _CMD_OUT)})"],
    f"{','.join(['()'] * _CMD_IN)}->{','.join(['()'] * _CMD_OUT)}",
    cache=True,
)
def _command_runs(
    i0: Any, i1: Any, i2: Any, i3: Any, i4: Any, i5: Any, i6: Any, i7: Any, i8: Any, i9:
    Any, i10: Any, i11: Any, i12: Any, i13: Any, i14: Any, i15: Any, i16: Any, i17: Any,
    i18: Any, i19: Any, i20: Any, i21: Any, i22: Any, i23: Any, i24: Any, i25: Any, i26:
    Any, i27: Any, i28: Any, i29: Any, i30: Any, i31: Any, i32: Any, i33: Any, i34: Any,
    i35: Any, i36: Any, i37: Any, i38: Any, i39: Any, i40: Any, i41: Any, i42: Any, i43:
    Any, i44: Any, i45: Any, i46: Any,
    o0: Any, o1: Any, o2: Any, o3: Any, o4: Any, o5: Any, o6: Any, o7: Any, o8: Any, o9:
    Any, o10: Any, o11: Any, o12: Any, o13: Any, o14: Any, o15: Any,
) -> None:  # fmt: skip
    r = _command(
        i0, i1, i2, i3, i4, i5, i6, i7, i8, i9, i10, i11, i12, i13, i14, i15, i16, i17, i18,
        i19, i20, i21, i22, i23, i24, i25, i26, i27, i28, i29, i30, i31, i32, i33, i34, i35,
        i36, i37, i38, i39, i40, i41, i42, i43, i44, i45, i46,
    )  # fmt: skip
    o0[0] = r[0]
    o1[0] = r[1]
    o2[0] = r[2]
    o3[0] = r[3]
    o4[0] = r[4]
    o5[0] = r[5]
    o6[0] = r[6]
    o7[0] = r[7]
    o8[0] = r[8]
    o9[0] = r[9]
    o10[0] = r[10]
    o11[0] = r[11]
    o12[0] = r[12]
    o13[0] = r[13]
    o14[0] = r[14]
    o15[0] = r[15]


def command(*args: Any) -> tuple[Any, ...]:
    """:func:`app.control.tick.command_one` per run: sixteen (N,) arrays."""
    with np.errstate(invalid="ignore", divide="ignore"):  # (app.core.kernels: compiled guards)
        return _command_runs(*args)


@numba.guvectorize(
    [
        f"void({', '.join(['float64'] * 13)}, float64[:, :], float64[:, :], "
        f"{', '.join(['float64[:]'] * 6)})"
    ],
    f"{','.join(['()'] * 13)},(n,k),(n,k)->(),(),(),(),(),()",
    cache=True,
)
def _goal_runs(
    a0: Any, a1: Any, a2: Any, a3: Any, a4: Any, a5: Any, a6: Any, a7: Any, a8: Any,
    a9: Any, a10: Any, a11: Any, a12: Any, grasp: Any, place: Any,
    o0: Any, o1: Any, o2: Any, o3: Any, o4: Any, o5: Any,
) -> None:  # fmt: skip
    r = _goal(a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, grasp, place)
    o0[0], o1[0], o2[0], o3[0], o4[0], o5[0] = r[0], r[1], r[2], r[3], r[4], r[5]


def goal(*args: Any) -> tuple[Any, ...]:
    """:func:`app.control.goals.goal_one` per run: six (N,) arrays (the phase's place, the item
    and the changed flag as floats)."""
    with np.errstate(invalid="ignore", divide="ignore"):  # (app.core.kernels: compiled guards)
        return _goal_runs(*args)
