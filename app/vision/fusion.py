"""Combine several cameras' estimates of one object into one position.

A weighted mean (weights from each view's pixel footprint at the object and how complete
its blob was) after gating out views that disagree with the median: an occluded or
mis-segmented view is usually off by several millimetres in one direction, while good views
agree to a fraction of a millimetre, so a median-centred gate removes it cleanly.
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
    keep = np.ones(len(valid), dtype=bool)
    if len(valid) >= 3:
        med = np.median(xy, axis=0)
        r = np.linalg.norm(xy - med, axis=1)
        keep = r <= max(gate_m, 3.0 * 1.4826 * float(np.median(r)))
    elif len(valid) == 2 and np.linalg.norm(xy[0] - xy[1]) > 2 * gate_m:
        keep = w == w.max()  # two views disagree: keep the more trustworthy one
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
