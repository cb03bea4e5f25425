"""Fusion of several cameras' estimates: consensus, outlier rejection, weights."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from app.vision.fusion import GATE_M, fuse
from app.vision.positioning import CameraEstimate


def _est(
    x: float,
    y: float,
    *,
    w: float = 1.0,
    z: float = 0.67,
    depth: bool = False,
    u: float = 5e-4,
    uz: float = 2e-4,
) -> CameraEstimate:
    return CameraEstimate(
        position=np.array([x, y, z]),
        face_height_m=0.03,
        z_from_depth=depth,
        sigma_m=1e-3,
        area_ratio=1.0,
        weight=w,
        silhouette_px=None,
        xy_uncertainty_m=u,
        z_uncertainty_m=uz,
        uncertainty_note=f"view of ±{1000 * u:.1f} mm",
    )


def test_one_view_off_by_millimetres_is_dropped() -> None:
    views = [_est(0.1, 0.1), _est(0.1003, 0.1), _est(0.1, 0.0998), _est(0.107, 0.1, w=5.0)]
    fused = fuse(list(enumerate(views)))
    assert fused is not None
    assert fused.dropped == (3,) and fused.used == (0, 1, 2)
    assert np.hypot(*(fused.position[:2] - (0.1001, 0.09993))) < 1e-4


def test_two_disagreeing_views_keep_the_more_trusted() -> None:
    fused = fuse([(0, _est(0.0, 0.0, w=1.0)), (1, _est(0.01, 0.0, w=3.0))])
    assert fused is not None and fused.used == (1,) and fused.position[0] == 0.01


def test_no_agreement_keeps_everything_and_reports_the_spread() -> None:
    fused = fuse([(0, _est(0.0, 0.0)), (1, _est(0.01, 0.0)), (2, _est(0.0, 0.01))])
    assert fused is not None and fused.used == (0, 1, 2) and fused.spread_m > 0.005


def test_rejected_views_and_depth_z() -> None:
    bad = CameraEstimate(**{**_est(0.5, 0.5).__dict__, "rejected": "cut off by the image border"})
    fused = fuse([(0, bad), (1, _est(0.0, 0.0, z=0.67)), (2, _est(0.0, 0.0, z=0.671, depth=True))])
    assert fused is not None and fused.used == (1, 2)
    assert fused.z_from_depth and fused.position[2] == 0.671
    assert fuse([(0, bad)]) is None


# The generator's geometry: good views within GOOD_M of the truth on each axis, the outlier
# OFF_MIN_M or more away from it. Each good view, and so their mean (fuse() weighs the kept
# views, all of weight 1 here), lies in that square: at most hypot(GOOD_M, GOOD_M) from the
# truth, a bound reached when every good view is drawn at the same corner.
GOOD_M = 4e-4
OFF_MIN_M = 0.004
GOOD_MEAN_MAX_M = math.hypot(GOOD_M, GOOD_M)
FLOAT_TOL_M = 1e-12  # rounding of coordinates near 0.2 m (their ulp is 2.8e-17)
# so fuse() can tell the outlier apart: it is beyond the gate of every good view (and of
# their mean), while the good views are all within the gate of one another
assert OFF_MIN_M - GOOD_MEAN_MAX_M > GATE_M and 2 * GOOD_MEAN_MAX_M < GATE_M


@settings(max_examples=60, deadline=None)
@given(
    good=st.lists(
        st.tuples(st.floats(-GOOD_M, GOOD_M), st.floats(-GOOD_M, GOOD_M)), min_size=3, max_size=6
    ),
    off=st.floats(OFF_MIN_M, 0.05),
    angle=st.floats(0, 2 * np.pi),
    weight=st.floats(0.1, 20.0),
)
# the draw that broke a hand-picked 0.5 mm bound: three views at (0.4, 0.32) mm, mean 0.51 mm off
@example(good=[(4e-4, 3.2e-4)] * 3, off=OFF_MIN_M, angle=0.0, weight=20.0)
# the bound itself: every good view at one corner, the outlier nearest to them at the same bearing
@example(good=[(GOOD_M, GOOD_M)] * 6, off=OFF_MIN_M, angle=np.pi / 4, weight=20.0)
def test_a_single_outlier_never_moves_the_result(
    good: list[tuple[float, float]], off: float, angle: float, weight: float
) -> None:
    views = [_est(0.2 + dx, -0.1 + dy) for dx, dy in good]
    outlier = _est(0.2 + off * np.cos(angle), -0.1 + off * np.sin(angle), w=weight)
    fused = fuse(list(enumerate([*views, outlier])))
    assert fused is not None
    assert fused.dropped == (len(views),) and fused.used == tuple(range(len(views)))
    # exactly the good views' mean, so the outlier moved nothing ...
    mean = np.mean([v.position[:2] for v in views], axis=0)
    assert np.hypot(*(fused.position[:2] - mean)) <= FLOAT_TOL_M
    # ... and within the good views' square of the truth
    assert np.hypot(*(fused.position[:2] - (0.2, -0.1))) <= GOOD_MEAN_MAX_M + FLOAT_TOL_M


def test_uncertainty_of_agreeing_views_is_their_weighted_own() -> None:
    views = [_est(0.1, 0.1, u=4e-4, w=2.0), _est(0.1001, 0.1, u=1e-3, w=1.0)]
    fused = fuse(list(enumerate(views)))
    assert fused is not None and fused.used == (0, 1)
    # not shrunk by the number of views: their errors need not be independent
    assert math.isclose(fused.xy_uncertainty_m, (2 * 4e-4 + 1e-3) / 3)
    assert fused.uncertainty_note == "view of ±1.0 mm" and fused.uncertainty_camera == 1
    assert math.isclose(fused.z_uncertainty_m, 2e-4)


def test_disagreement_sets_the_uncertainty_when_nothing_tells_who_is_right() -> None:
    two = fuse([(0, _est(0.0, 0.0, w=1.0)), (1, _est(0.01, 0.0, w=3.0))])
    assert two is not None and two.used == (1,)
    assert two.xy_uncertainty_m >= 0.01 - 1e-12 and "disagree by 10.0 mm" in two.uncertainty_note
    assert two.uncertainty_camera is None
    three = fuse([(0, _est(0.0, 0.0)), (1, _est(0.01, 0.0)), (2, _est(0.0, 0.01))])
    assert three is not None and three.xy_uncertainty_m == three.spread_m > 0.005
    # a majority against one outlier: the outlier does not widen the result
    four = fuse(
        list(enumerate([_est(0.1, 0.1), _est(0.1002, 0.1), _est(0.1, 0.1002), _est(0.11, 0.1)]))
    )
    assert four is not None and four.dropped == (3,) and four.xy_uncertainty_m < 1e-3


def test_z_uncertainty_covers_the_depth_views_spread() -> None:
    fused = fuse(
        [(0, _est(0.0, 0.0, z=0.670, depth=True)), (1, _est(0.0, 0.0, z=0.676, depth=True))]
    )
    assert fused is not None and fused.z_from_depth
    assert math.isclose(fused.z_uncertainty_m, 0.003, rel_tol=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    views=st.lists(
        st.tuples(
            st.floats(-GATE_M, GATE_M),
            st.floats(-GATE_M, GATE_M),
            st.floats(1e-4, 1e-2),
            st.floats(0.1, 10.0),
        ),
        min_size=1,
        max_size=6,
    )
)
def test_fused_uncertainty_never_below_what_the_views_show(
    views: list[tuple[float, float, float, float]],
) -> None:
    # Views within a gate of one point, each with its own uncertainty and weight: whatever
    # fuse() keeps, the result is no more certain than its least uncertain used view, nor
    # than the distance from it to any used view.
    ests = [_est(0.2 + dx, -0.1 + dy, u=u, w=w) for dx, dy, u, w in views]
    fused = fuse(list(enumerate(ests)))
    assert fused is not None
    used = [ests[i] for i in fused.used]
    assert fused.xy_uncertainty_m >= min(e.xy_uncertainty_m for e in used) - FLOAT_TOL_M
    assert fused.xy_uncertainty_m >= fused.spread_m - FLOAT_TOL_M
