"""The simulator's per-run functions compiled for a batch (as :mod:`app.core.kernels`)."""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numba.extending import register_jitable

from app.core import kernels as _core  # noqa: F401  (registers the core's plain helpers)
from app.sim import gripper as gr
from app.sim import robot as rb

for _f in (rb.tip_position, rb._lag, rb._pos):
    register_jitable(_f)

_advance = numba.njit(cache=True)(rb.advance)
_item = numba.njit(cache=True)(gr.item_one)

_IN, _OUT = 37, 15


@numba.guvectorize(
    [f"void({', '.join(['float64'] * _IN)}, {', '.join(['float64[:]'] * _OUT)})"],
    f"{','.join(['()'] * _IN)}->{','.join(['()'] * _OUT)}",
    cache=True,
)
def _advance_runs(
    a0: Any, a1: Any, a2: Any, a3: Any, a4: Any, a5: Any, a6: Any, a7: Any, a8: Any,
    a9: Any, a10: Any, a11: Any, a12: Any, a13: Any, a14: Any, a15: Any, a16: Any, a17: Any,
    a18: Any, a19: Any, a20: Any, a21: Any, a22: Any, a23: Any, a24: Any, a25: Any, a26: Any,
    a27: Any, a28: Any, a29: Any, a30: Any, a31: Any, a32: Any, a33: Any, a34: Any, a35: Any,
    a36: Any,
    o0: Any, o1: Any, o2: Any, o3: Any, o4: Any, o5: Any, o6: Any, o7: Any, o8: Any, o9: Any,
    o10: Any, o11: Any, o12: Any, o13: Any, o14: Any,
) -> None:  # fmt: skip
    r = _advance(
        a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14, a15, a16, a17, a18,
        a19, a20, a21, a22, a23, a24, a25, a26, a27, a28, a29, a30, a31, a32, a33, a34, a35,
        a36,
    )  # fmt: skip
    o0[0], o1[0], o2[0], o3[0], o4[0] = r[0], r[1], r[2], r[3], r[4]
    o5[0], o6[0], o7[0], o8[0], o9[0] = r[5], r[6], r[7], r[8], r[9]
    o10[0], o11[0], o12[0], o13[0], o14[0] = r[10], r[11], r[12], r[13], r[14]


def advance(*args: Any) -> tuple[Any, ...]:
    """:func:`app.sim.robot.advance` per run: fifteen (N,) arrays."""
    with np.errstate(invalid="ignore", divide="ignore"):  # (app.core.kernels: compiled guards)
        return _advance_runs(*args)


_ITEM_IN, _ITEM_OUT = 27, 14


@numba.guvectorize(
    [f"void({', '.join(['float64'] * _ITEM_IN)}, {', '.join(['float64[:]'] * _ITEM_OUT)})"],
    f"{','.join(['()'] * _ITEM_IN)}->{','.join(['()'] * _ITEM_OUT)}",
    cache=True,
)
def _item_runs(
    i0: Any, i1: Any, i2: Any, i3: Any, i4: Any, i5: Any, i6: Any, i7: Any, i8: Any, i9:
    Any, i10: Any, i11: Any, i12: Any, i13: Any, i14: Any, i15: Any, i16: Any, i17: Any,
    i18: Any, i19: Any, i20: Any, i21: Any, i22: Any, i23: Any, i24: Any, i25: Any, i26:
    Any,
    o0: Any, o1: Any, o2: Any, o3: Any, o4: Any, o5: Any, o6: Any, o7: Any, o8: Any, o9:
    Any, o10: Any, o11: Any, o12: Any, o13: Any,
) -> None:  # fmt: skip
    r = _item(
        i0, i1, i2, i3, i4, i5, i6, i7, i8, i9, i10, i11, i12, i13, i14, i15, i16, i17, i18,
        i19, i20, i21, i22, i23, i24, i25, i26,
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


def item(*args: Any) -> tuple[Any, ...]:
    """:func:`app.sim.gripper.item_one` per run: fourteen (N,) arrays."""
    with np.errstate(invalid="ignore", divide="ignore"):  # (app.core.kernels: compiled guards)
        return _item_runs(*args)
