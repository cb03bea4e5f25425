"""Combine several cameras' estimates of one object into one position.

A weighted mean (weights from each view's pixel footprint at the object and how complete
its blob was) over the views that agree: good views agree to a fraction of a millimetre,
while an occluded or mis-segmented view is off by several millimetres in one direction. So
the consensus is built around the view with the most others within ``gate_m`` (a lone
outlier can never be it while two good views agree), and views beyond the gate of the
consensus are dropped.

The fused position's uncertainty is the largest of what the evidence allows: the views' own
uncertainties (weighted like the positions, not shrunk by their number, because their errors
need not be independent: a face in shadow is in shadow for every camera), how far the used
views lie from the result, and, when as many views were dropped as kept, how far the nearest
dropped one is (nothing then says which side is right).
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
    xy_uncertainty_m: float = float("inf")  # from the evidence, see the module docstring
    z_uncertainty_m: float = float("inf")
    uncertainty_note: str = ""  # what sets the xy uncertainty, in words
    uncertainty_camera: int | None = None  # the camera the note is about, if one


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
    kept = [(i, e) for (i, e), k in zip(valid, keep, strict=True) if k]
    depth = [(i, e) for i, e in kept if e.z_from_depth]
    zsrc = depth or kept
    zw = np.array([e.weight for _, e in zsrc])
    zs = np.array([e.position[2] for _, e in zsrc])
    z = float(np.dot(zw, zs) / zw.sum())
    dist = np.linalg.norm(xy - fused_xy, axis=1)
    spread = float(np.max(dist[keep]))

    views_u = float(np.dot(wk, [e.xy_uncertainty_m for _, e in kept]) / wk.sum())
    worst = max(kept, key=lambda ie: ie[1].xy_uncertainty_m)
    terms = {worst[1].uncertainty_note: views_u}
    if len(kept) > 1:
        terms[f"the used cameras lie up to {1000 * spread:.1f} mm apart from the result"] = spread
    n_dropped = int((~keep).sum())
    if n_dropped and n_dropped >= len(kept):
        nearest = float(np.min(dist[~keep]))
        terms[
            f"{n_dropped} camera(s) disagree by {1000 * nearest:.1f} mm or more with the "
            f"{len(kept)} used, and nothing tells which is right"
        ] = nearest
    note = max(terms, key=lambda k: terms[k])
    z_views = float(np.dot(zw, [e.z_uncertainty_m for _, e in zsrc]) / zw.sum())
    z_spread = float(np.max(np.abs(zs - z)))
    return FusedPosition(
        position=np.array([fused_xy[0], fused_xy[1], z]),
        used=tuple(i for i, _ in kept),
        dropped=tuple(i for (i, _), k in zip(valid, keep, strict=True) if not k),
        spread_m=spread,
        z_from_depth=bool(depth),
        xy_uncertainty_m=terms[note],
        z_uncertainty_m=max(z_views, z_spread),
        uncertainty_note=note,
        uncertainty_camera=worst[0] if note == worst[1].uncertainty_note else None,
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
