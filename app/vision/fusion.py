"""Combine several cameras' estimates of one object into one position.

A weighted mean (weights from each view's pixel footprint at the object and how complete
its blob was) over the views that agree: good views agree to a fraction of a millimetre,
while an occluded or mis-segmented view is off by several millimetres in one direction. So
the consensus is built around the view with the most others within ``gate_m`` (a lone
outlier can never be it while two good views agree), and views beyond the gate of the
consensus are dropped.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.vision.positioning import CameraEstimate

F64 = NDArray[np.float64]

GATE_M = 0.003  # smallest disagreement (xy) that gets a view dropped


@dataclass(frozen=True)
class FusedPosition:
    """One object's position in the base frame (metres) and how it was obtained."""

    position: F64  # (3,) x, y of the object, z of its detected face
    used: tuple[int, ...]  # indices (into the estimates' cameras) that went into it
    dropped: tuple[int, ...]  # valid views gated out as outliers
    spread_m: float  # largest xy distance from a used view to the result
    z_from_depth: bool


def fuse(
    estimates: Sequence[tuple[int, CameraEstimate]], *, gate_m: float = GATE_M
) -> FusedPosition | None:
    """Fuse ``(camera index, estimate)`` pairs; None when no camera has a valid view."""
    valid = [(i, e) for i, e in estimates if e.rejected is None and e.weight > 0]
    if not valid:
        return None
    xy = np.array([e.position[:2] for _, e in valid])
    w = np.array([e.weight for _, e in valid])
    keep = _consensus(xy, w, gate_m)
    wk = w[keep]
    fused_xy = (xy[keep] * wk[:, None]).sum(axis=0) / wk.sum()
    kept = [e for (_, e), k in zip(valid, keep, strict=True) if k]
    depth = [e for e in kept if e.z_from_depth]
    zsrc = depth or kept
    zw = np.array([e.weight for e in zsrc])
    z = float(np.dot(zw, [e.position[2] for e in zsrc]) / zw.sum())
    spread = float(np.max(np.linalg.norm(xy[keep] - fused_xy, axis=1)))
    return FusedPosition(
        position=np.array([fused_xy[0], fused_xy[1], z]),
        used=tuple(i for (i, _), k in zip(valid, keep, strict=True) if k),
        dropped=tuple(i for (i, _), k in zip(valid, keep, strict=True) if not k),
        spread_m=spread,
        z_from_depth=bool(depth),
    )


def _consensus(xy: F64, w: F64, gate_m: float) -> NDArray[np.bool_]:
    """Which views to keep: those within ``gate_m`` of the weighted mean of the best-supported
    view's neighbours. With two disagreeing views the more trustworthy one wins; when no two of
    three or more views agree, all are kept (nothing to tell the outlier by)."""
    n = len(xy)
    if n == 1:
        return np.ones(1, dtype=bool)
    d = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=2)
    if n == 2:
        return np.ones(2, dtype=bool) if d[0, 1] <= 2 * gate_m else w == w.max()
    # Most neighbours within the gate, then the smallest total distance; weights play no
    # part here, so a confident but wrong view cannot become the centre.
    support = (d <= gate_m).sum(axis=1)
    medoid = int(np.lexsort((d.sum(axis=1), -support))[0])
    near = d[medoid] <= gate_m
    if near.sum() < 2:
        return np.ones(n, dtype=bool)
    centre = (xy[near] * w[near, None]).sum(axis=0) / w[near].sum()
    keep = np.linalg.norm(xy - centre, axis=1) <= gate_m
    return keep if keep.any() else near
