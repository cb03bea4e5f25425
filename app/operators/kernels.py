"""The simulated operator's per-run functions compiled for a batch (as :mod:`app.core.kernels`)."""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from app.core import kernels as _core  # noqa: F401  (registers the core's plain helpers)
from app.operators import human

_hand = numba.njit(cache=True)(human.hand_one)


@numba.guvectorize(
    [f"void({', '.join(['float64'] * 12)}, float64[:], float64[:], float64[:])"],
    f"{','.join(['()'] * 12)}->(),(),()",
    cache=True,
)
def _hand_runs(
    a0: Any, a1: Any, a2: Any, a3: Any, a4: Any, a5: Any, a6: Any, a7: Any, a8: Any,
    a9: Any, a10: Any, a11: Any, o0: Any, o1: Any, o2: Any,
) -> None:  # fmt: skip
    o0[0], o1[0], o2[0] = _hand(a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11)


def hand(*args: Any) -> tuple[Any, Any, Any]:
    """:func:`app.operators.human.hand_one` per run: three (N,) arrays."""
    with np.errstate(invalid="ignore", divide="ignore"):  # (app.core.kernels: compiled guards)
        return _hand_runs(*args)
