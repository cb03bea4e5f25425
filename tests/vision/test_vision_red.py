"""Red objects: hue ranges across the wrap at 0/179, and no silent wrong answers when only
part of a cube is segmented (issue 16).

The default scene's ``item_1`` is red (#d62728): after noise and white balance its pixels
sit at hue 178..1, on both sides of the wrap, and which side a face lands on changes with
the camera and the light. The views are the session's renders (default light, dark, bright).
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from app.core.scene import Scene
from app.vision.calibration import calibrate
from app.vision.camera_file import HUE_BINS, CameraFile, ObjectSpec, resolve_hue_ranges
from app.vision.detection import find_blob, to_hsv
from app.vision.positioning import estimate_position
from app.vision.scan import locate
from app.vision.sim_accuracy import red_variant, with_hsv_range
from app.vision.synthetic import RenderedView, camera_file_for, default_rig, render_view

# The ranges people write for red by hand: one side of the wrap each.
BY_HAND = {
    "touching 0": ((0, 120, 90), (8, 255, 255)),
    "touching 179": ((172, 120, 90), (179, 255, 255)),
}


def _file(**hues: tuple[int, int]) -> CameraFile:
    """A camera file with only the given objects' hue ranges (saturation, value as usual)."""
    cam = camera_file_for(Scene(), default_rig()[0])
    objects = {
        name: ObjectSpec(hsv_low=(lo, 90, 35), hsv_high=(hi, 255, 255), height_m=0.03)
        for name, (lo, hi) in hues.items()
    }
    return cam.model_copy(update={"objects": objects})


def _hues(spec: ObjectSpec) -> set[int]:
    lo, hi = spec.hsv_low[0], spec.hsv_high[0]
    return set(range(lo, hi + 1)) if lo <= hi else set(range(lo, HUE_BINS)) | set(range(hi + 1))


def test_a_range_touching_the_wrap_is_taken_across_it_with_a_warning() -> None:
    cam, notes = resolve_hue_ranges(_file(item_1=(0, 8), item_2=(50, 70)))
    assert cam.objects["item_1"].hsv_low[0] == 171 and cam.objects["item_1"].hsv_high[0] == 8
    assert cam.objects["item_1"].hsv_low[1:] == (90, 35)  # saturation and value untouched
    assert len(notes) == 1 and notes[0].startswith("item_1: hue range 0..8 touches hue 0")
    cam, notes = resolve_hue_ranges(_file(item_1=(172, 179)))
    assert (cam.objects["item_1"].hsv_low[0], cam.objects["item_1"].hsv_high[0]) == (172, 7)
    assert "item_1" in notes[0] and "179" in notes[0]
    # wrapped explicitly, the full circle, or clear of the wrap: as written, no warning
    for hues in ((170, 8), (0, 179), (5, 20), (100, 178)):
        original = _file(item_1=hues)
        assert resolve_hue_ranges(original) == (original, ())


def test_the_wrap_stops_short_of_another_objects_hues() -> None:
    cam, notes = resolve_hue_ranges(_file(item_1=(0, 8), target_1=(160, 175)))
    assert (cam.objects["item_1"].hsv_low[0], cam.objects["item_1"].hsv_high[0]) == (176, 8)
    assert "stopped short" in notes[0]
    cam, notes = resolve_hue_ranges(_file(item_1=(0, 8), target_1=(160, 179)))
    assert cam.objects["item_1"].hsv_low[0] == 0 and "not wrapped" in notes[0]
    assert any(n.startswith("target_1:") for n in notes)  # both ambiguous, both named


@given(
    high=st.integers(0, HUE_BINS - 2),
    other=st.tuples(st.integers(0, HUE_BINS - 1), st.integers(0, HUE_BINS - 1)),
)
def test_wrapping_keeps_the_range_and_takes_no_other_objects_hue(
    high: int, other: tuple[int, int]
) -> None:
    # Any range [0, high] next to any other object's range on the 180-hue circle.
    original = _file(item_1=(0, high), item_2=other)
    cam, notes = resolve_hue_ranges(original)
    before, after = _hues(original.objects["item_1"]), _hues(cam.objects["item_1"])
    taken = _hues(original.objects["item_2"])
    assert before <= after and len(after) <= 2 * len(before)
    assert not (after - before) & taken
    assert any(n.startswith("item_1:") for n in notes)


def test_red_cube_by_hand_ranges_in_every_view_and_light(
    scene: Scene,
    default_views: list[RenderedView],
    lit_views: tuple[str, list[RenderedView]],
    kit: SimpleNamespace,
) -> None:
    label, lit = lit_views
    extra = default_views if label == "bright" else []  # the default light once, not per param
    for k, view in enumerate([*extra, *lit]):
        how = sorted(BY_HAND)[k % 2]
        lo, hi = BY_HAND[how]
        if label == "dark":  # at gain 0.5 the cube's value is under the by-hand floor of 90
            lo = (lo[0], lo[1], view.camera_file.objects["item_1"].hsv_low[2])
        (red,) = with_hsv_range([view], "item_1", hsv_low=lo, hsv_high=hi)
        result = locate(kit.inputs([red]))
        where = f"{label} {view.camera.name} range {how}"
        kit.assert_no_silent_error(result, scene, label=where)
        assert "item_1" in result.positions(), (where, result.uncertain, result.missing_reasons)
        assert any("item_1" in w and "across the wrap" in w for w in result.warnings), where


def test_red_target_and_other_reds_across_the_wrap(kit: SimpleNamespace) -> None:
    # A red disc (hue 177) and the cube turned purple, one camera, range touching 0.
    red_scene, red = red_variant(Scene(), 1)
    assert red == "target_1"
    view = render_view(red_scene, default_rig()[2], seed=3)
    (lo, hi) = BY_HAND["touching 0"]
    result = locate(kit.inputs(with_hsv_range([view], red, hsv_low=lo, hsv_high=hi)))
    kit.assert_accurate(result, red_scene, check_z=True, label="red target")
    kit.assert_no_silent_error(result, red_scene, label="red target")


def test_half_segmented_cube_carries_an_uncertainty_that_covers_its_error(
    scene: Scene,
    default_views: list[RenderedView],
    lit_views: tuple[str, list[RenderedView]],
    kit: SimpleNamespace,
) -> None:
    """One side of the wrap only (the range as written, before the wrap is taken): the blob
    is part of the cube, one face or a speckle. Whatever the view makes of it, the estimate's
    uncertainty covers the true error, so a blob off by more than the target says so."""
    truth = kit.truth(scene)["item_1"]
    partial = []
    label, lit = lit_views
    extra = default_views if label == "dark" else []  # the default light once, not per param
    for view in [*extra, *lit]:
        cal = calibrate(view.image, view.camera_file)
        hsv = to_hsv(view.image)
        for lo, hi in BY_HAND.values():
            spec = view.camera_file.objects["item_1"].model_copy(
                update={"hsv_low": lo, "hsv_high": hi}
            )
            blob = find_blob(hsv, spec)
            if blob is None:
                continue
            est = estimate_position(blob, spec, cal, view.camera_file, depth_m=view.depth_mm / 1e3)
            err = float(np.hypot(*(est.position[:2] - truth[:2])))
            assert err <= est.xy_uncertainty_m, (view.camera.name, lo, err, est)
            if err > kit.XY_TOL_M:
                partial.append((view.camera.name, est.overlap))
                assert est.xy_uncertainty_m > kit.XY_TOL_M and est.overlap < 0.9
    # seed 7's cam_3 has its red faces split across the wrap: the case this test is about
    assert partial or not extra, "no partly segmented view: the test lost its case"


def test_blocked_wrap_gives_missing_or_uncertain_never_a_wrong_position(
    scene: Scene, default_views: list[RenderedView], kit: SimpleNamespace
) -> None:
    # Another object in the file owns the hues past the wrap, so item_1's [0, 8] cannot be
    # taken across it: the red cube is only partly segmented, as in the views.
    views = []
    for view in default_views:
        objects = dict(view.camera_file.objects)
        objects["item_1"] = objects["item_1"].model_copy(
            update={"hsv_low": (0, 120, 90), "hsv_high": (8, 255, 255)}
        )
        objects["marker"] = objects["item_1"].model_copy(
            update={"hsv_low": (150, 120, 90), "hsv_high": (179, 255, 255)}
        )
        cam = view.camera_file.model_copy(update={"objects": objects})
        views.append(dataclasses.replace(view, camera_file=cam))
    for subset in ([v] for v in views):
        result = locate(kit.inputs(subset))
        kit.assert_no_silent_error(result, scene, label=subset[0].camera.name)
        assert any("item_1" in w and "not wrapped" in w for w in result.warnings)
        assert "item_1" in result.missing or "item_1" in result.uncertain, result.positions()
        data = result.to_json()
        assert "item_1" not in data["objects"]
        assert data["missing_reasons"].get("item_1") or data["uncertain"]["item_1"]["reason"]


def test_fused_red_views_report_their_evidence(
    scene: Scene, default_views: list[RenderedView], kit: SimpleNamespace
) -> None:
    lo, hi = BY_HAND["touching 179"]
    views = with_hsv_range(default_views[:2], "item_1", hsv_low=lo, hsv_high=hi)
    result = locate(kit.inputs(views))
    kit.assert_accurate(result, scene, check_z=True, label="two views")
    detail = result.to_json()["details"]["item_1"]
    assert 0 < detail["uncertainty_mm"]["xy"] <= 3.0 and detail["uncertain"] is False
    assert set(detail["views"]) == {"cam_1", "cam_2"}
    assert all(0.9 < v["blob_overlap"] <= 1.0 for v in detail["views"].values()), detail
