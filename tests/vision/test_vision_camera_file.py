"""Camera file validation: a malformed file names the offending field."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.vision.camera_file import (
    color_hue,
    hsv_ranges_for_colors,
    load_camera_file,
    parse_camera_file,
)
from app.vision.errors import CameraFileError

EXAMPLE: dict[str, Any] = {
    "intrinsics": {"fx": 900.0, "fy": 900.0, "cx": 640.0, "cy": 360.0, "dist": [0, 0, 0, 0, 0]},
    "board": {
        "inner_corners": [9, 6],
        "square_m": 0.025,
        "base_T_board": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.7], [0, 0, 0, 1]],
    },
    "objects": {
        "item_1": {"hsv_low": [0, 120, 80], "hsv_high": [10, 255, 255], "height_m": 0.03},
        "target_1": {"hsv_low": [100, 120, 80], "hsv_high": [130, 255, 255], "height_m": 0.0},
    },
}


def test_example_from_the_docs_parses() -> None:
    cam = parse_camera_file(json.dumps(EXAMPLE))
    assert cam.board.inner_corners == (9, 6)
    assert cam.objects["item_1"].kind == "box" and cam.objects["item_1"].footprint == 0.03
    assert cam.objects["target_1"].kind == "disc" and cam.objects["target_1"].footprint is None
    assert cam.board.object_points()[1].tolist() == [0.025, 0.0, 0.0]


def _broken(path: list[str | int], value: Any) -> dict[str, Any]:
    data = copy.deepcopy(EXAMPLE)
    node: Any = data
    for key in path[:-1]:
        node = node[key]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


_DELETE = object()


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (["intrinsics", "fx"], _DELETE, "intrinsics.fx"),
        (["intrinsics", "fx"], -5, "intrinsics.fx"),
        (["intrinsics", "dist"], [0, 0, 0], "intrinsics.dist"),
        (["intrinsics", "fz"], 1.0, "intrinsics.fz"),
        (["board", "inner_corners"], [9, 7], "board.inner_corners"),
        (["board", "square_m"], "big", "board.square_m"),
        (
            ["board", "base_T_board"],
            [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.7], [0, 0, 0, 1]],
            "board.base_T_board",
        ),
        (["objects", "item_1", "hsv_low"], [200, 0, 0], "objects.item_1.hsv_low[0]"),
        (["objects", "target_1", "height_m"], _DELETE, "objects.target_1.height_m"),
        (["objects"], {}, "objects"),
    ],
)
def test_malformed_field_is_named(path: list[str | int], value: Any, field: str) -> None:
    with pytest.raises(CameraFileError) as exc:
        parse_camera_file(json.dumps(_broken(path, value)), source="cam.json")
    assert exc.value.field == field
    assert f"field '{field}'" in str(exc.value)
    assert str(exc.value).startswith("cam.json: ")


def test_not_json_and_missing_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(CameraFileError, match="not valid JSON"):
        load_camera_file(bad)
    with pytest.raises(CameraFileError, match="cannot read camera file"):
        load_camera_file(tmp_path / "nope.json")


def test_hsv_ranges_for_the_default_colours_do_not_overlap() -> None:
    colors = {"red": "#d62728", "green": "#2ca02c", "blue": "#1f77b4", "orange": "#ff7f0e"}
    ranges = hsv_ranges_for_colors(colors)
    lo, hi = ranges["red"]
    assert lo[0] > hi[0], "red must wrap through hue 0"

    def hues(r: tuple[tuple[int, int, int], tuple[int, int, int]]) -> set[int]:
        a, b = r[0][0], r[1][0]
        return set(range(a, b + 1)) if a <= b else set(range(a, 180)) | set(range(0, b + 1))

    sets = {k: hues(r) for k, r in ranges.items()}
    for k, s in sets.items():
        assert color_hue(colors[k]) in s
        for k2, s2 in sets.items():
            if k != k2:
                assert not s & s2, (k, k2)


@given(
    st.from_regex(r"#[0-9a-f]{6}", fullmatch=True), st.from_regex(r"#[0-9a-f]{6}", fullmatch=True)
)
def test_hsv_ranges_contain_their_colour(c1: str, c2: str) -> None:
    ranges = hsv_ranges_for_colors({"a": c1, "b": c2})
    for name, c in (("a", c1), ("b", c2)):
        (lo, _, _), (hi, _, _) = ranges[name]
        h = color_hue(c)
        inside = lo <= h <= hi if lo <= hi else (h >= lo or h <= hi)
        assert inside, (c, ranges[name])
