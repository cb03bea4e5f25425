"""Camera file: intrinsics, the calibration board's pose and the objects to look for.

One JSON file per camera. It is validated with pydantic (unknown fields are rejected), so
a malformed file yields a :class:`CameraFileError` that names the offending field.

Frames: the robot base frame has z along gravity (down). ``board.base_T_board`` is the
board's pose in that frame, with OpenCV's object-point convention: origin at the first inner
corner, x along the first row of ``inner_corners[0]`` corners, y along the other side and
z = x × y, which for a board lying on the table points *into* the table, away from the
cameras. The corner square next to the origin (outside it, at board x < 0, y < 0) is black;
this, plus the cameras being on the -z side, fixes the board frame without ambiguity.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Annotated, Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from app.vision.errors import CameraFileError

Finite = Annotated[float, Field(allow_inf_nan=False)]
Hue = Annotated[int, Field(ge=0, le=179)]
Byte = Annotated[int, Field(ge=0, le=255)]


class Intrinsics(BaseModel):
    """Pinhole intrinsics in pixels plus OpenCV distortion coefficients."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    fx: Finite = Field(gt=0)
    fy: Finite = Field(gt=0)
    cx: Finite
    cy: Finite
    dist: tuple[Finite, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @field_validator("dist")
    @classmethod
    def _dist_len(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if len(v) not in (4, 5, 8, 12, 14):
            raise ValueError("need 4, 5, 8, 12 or 14 OpenCV distortion coefficients")
        return v

    def matrix(self) -> NDArray[np.float64]:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def dist_array(self) -> NDArray[np.float64]:
        return np.asarray(self.dist, dtype=np.float64)


class Board(BaseModel):
    """The chessboard on the table and where it is in the robot base frame."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    inner_corners: tuple[Annotated[int, Field(ge=3)], Annotated[int, Field(ge=3)]]
    square_m: Finite = Field(gt=0, le=0.5)
    base_T_board: tuple[
        tuple[Finite, Finite, Finite, Finite],
        tuple[Finite, Finite, Finite, Finite],
        tuple[Finite, Finite, Finite, Finite],
        tuple[Finite, Finite, Finite, Finite],
    ]

    @field_validator("inner_corners")
    @classmethod
    def _asymmetric(cls, v: tuple[int, int]) -> tuple[int, int]:
        # An odd + even count makes the colour pattern change under a 180° turn, which is
        # how calibration tells the board's origin from its opposite corner.
        if (v[0] + v[1]) % 2 == 0:
            raise ValueError("one count must be even and the other odd (e.g. [9, 6])")
        return v

    @field_validator("base_T_board")
    @classmethod
    def _rigid(cls, v: tuple[tuple[float, ...], ...]) -> tuple[tuple[float, ...], ...]:
        m = np.asarray(v, dtype=np.float64)
        r = m[:3, :3]
        if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
            raise ValueError("last row must be [0, 0, 0, 1]")
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-4) or np.linalg.det(r) < 0:
            raise ValueError("rotation part must be orthonormal with determinant +1")
        return v

    def pose(self) -> NDArray[np.float64]:
        """``base_T_board`` as a 4x4 array."""
        return np.asarray(self.base_T_board, dtype=np.float64)

    def object_points(self) -> NDArray[np.float64]:
        """Inner-corner positions in the board frame, in OpenCV's row-major order."""
        w, h = self.inner_corners
        jj, ii = np.mgrid[0:h, 0:w]
        pts = np.stack([ii.ravel(), jj.ravel(), np.zeros(w * h)], axis=1)
        return pts.astype(np.float64) * self.square_m


class ObjectSpec(BaseModel):
    """How to find one object: its HSV colour range and its geometry.

    ``height_m`` is the height of the detected (top) face above the table: the cube edge
    for a cube, 0 for a flat target. ``footprint_m`` (cube edge, disc diameter) is only used
    to correct the small perspective bias of the blob centroid; it defaults to ``height_m``
    for boxes. OpenCV hue runs 0..179 on a circle (179 is next to 0): ``hsv_low[0] >
    hsv_high[0]`` means a range that wraps through 0 (red), and a range that touches hue 0 or
    179 is taken across the wrap too (see :func:`resolve_hue_ranges`).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    hsv_low: tuple[Hue, Byte, Byte]
    hsv_high: tuple[Hue, Byte, Byte]
    height_m: Finite = Field(ge=0, le=0.5)
    shape: Literal["box", "disc"] | None = None
    footprint_m: Finite | None = Field(default=None, gt=0, le=0.5)
    min_area_px: int = Field(default=60, ge=1)

    @model_validator(mode="after")
    def _ranges(self) -> ObjectSpec:
        for k, name in ((1, "saturation"), (2, "value")):
            if self.hsv_low[k] > self.hsv_high[k]:
                raise ValueError(f"hsv_low: {name} must not exceed hsv_high's")
        return self

    @property
    def kind(self) -> Literal["box", "disc"]:
        """``box`` for an object with height, ``disc`` for a flat one, unless given."""
        if self.shape is not None:
            return self.shape
        return "box" if self.height_m > 0 else "disc"

    @property
    def footprint(self) -> float | None:
        if self.footprint_m is not None:
            return self.footprint_m
        return self.height_m if self.kind == "box" and self.height_m > 0 else None


class CameraFile(BaseModel):
    """Everything needed to calibrate one camera and locate objects in its image."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str | None = None
    image_size: tuple[Annotated[int, Field(gt=0)], Annotated[int, Field(gt=0)]] | None = Field(
        default=None, description="[width, height] in pixels; checked against the image"
    )
    intrinsics: Intrinsics
    board: Board
    objects: dict[str, ObjectSpec] = Field(min_length=1)


def _field_path(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(file)"


def parse_camera_file(
    data: bytes | str | dict[str, Any], *, source: str = "camera file"
) -> CameraFile:
    """Validate a camera file given as JSON text/bytes or an already-parsed dict.

    Raises:
        CameraFileError: not JSON, or a field is missing/wrong; the message names the field.
    """
    if isinstance(data, bytes | str):
        try:
            data = json.loads(data)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise CameraFileError(f"{source}: not valid JSON ({exc})") from exc
    try:
        return CameraFile.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = _field_path(tuple(err["loc"]))
        msg = err["msg"].removeprefix("Value error, ")
        more = f" (and {exc.error_count() - 1} more problem(s))" if exc.error_count() > 1 else ""
        raise CameraFileError(f"{source}: field '{field}': {msg}{more}", field=field) from exc


def dumps_compact(data: Any) -> str:
    """JSON with ``indent=2`` but lists of numbers on one line (matrices stay readable)."""
    text = json.dumps(data, indent=2)
    return re.sub(
        r"\[\s*([-+0-9.eE]+(?:,\s*[-+0-9.eE]+)*)\s*\]",
        lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]",
        text,
    )


def save_camera_file(camera: CameraFile, path: str | Path) -> None:
    """Write a camera file (optional fields left out when unset)."""
    data = camera.model_dump(mode="json", exclude_none=True)
    Path(path).write_text(dumps_compact(data) + "\n")


def load_camera_file(path: str | Path) -> CameraFile:
    """Read and validate a camera file from disk."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise CameraFileError(f"cannot read camera file {path}: {exc.strerror}") from exc
    return parse_camera_file(raw, source=str(path))


HsvRange = tuple[tuple[int, int, int], tuple[int, int, int]]


def color_hue(color: str) -> int:
    """OpenCV hue (0..179) of a ``#rrggbb`` colour."""
    bgr = np.array([[[int(color[i : i + 2], 16) for i in (5, 3, 1)]]], dtype=np.uint8)
    return int(cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)[0, 0, 0])


def hsv_ranges_for_colors(
    colors: dict[str, str], *, hue_tol: int = 12, min_sat: int = 90, min_val: int = 35
) -> dict[str, HsvRange]:
    """HSV ranges for a set of ``#rrggbb`` colours, each as wide as ``hue_tol`` allows
    without reaching half-way to another colour's hue (ranges may wrap through red).

    Wide hue ranges are what keeps a colour recognisable when the lighting is off: an
    over-exposed orange drifts towards yellow as its red channel clips. The value floor is
    low on purpose: the shaded side faces of a cube in dim light must still be segmented,
    or its silhouette, and so its position, would be biased.
    """
    hues = {name: color_hue(c) for name, c in colors.items()}
    out: dict[str, HsvRange] = {}
    for name, h in hues.items():
        lo_tol = hi_tol = hue_tol
        for other, h2 in hues.items():
            d = (h2 - h + 90) % 180 - 90  # signed hue difference in [-90, 90)
            if other == name or d == 0:
                continue
            if d > 0:
                hi_tol = min(hi_tol, (d - 1) // 2)
            else:
                lo_tol = min(lo_tol, (-d - 1) // 2)
        out[name] = (((h - lo_tol) % 180, min_sat, min_val), ((h + hi_tol) % 180, 255, 255))
    return out


HUE_BINS = 180  # OpenCV's 8-bit hue: 0..179, degrees / 2


def _hue_set(low: int, high: int) -> set[int]:
    """The hues a range covers; low > high wraps through 0."""
    if low <= high:
        return set(range(low, high + 1))
    return set(range(low, HUE_BINS)) | set(range(0, high + 1))


def resolve_hue_ranges(camera: CameraFile) -> tuple[CameraFile, tuple[str, ...]]:
    """The camera file with every hue range that touches the wrap taken across it, and a
    note per object whose range was ambiguous.

    Why: hue is an angle, so red lies on both sides of 0. A range written ``[0, 8]`` or
    ``[172, 179]`` sees only half of a red object once noise scatters its hue over 178..2,
    and the half-blob it finds is in the wrong place. A range that touches hue 0 (or 179) and
    does not already wrap (``low > high``) is extended past the wrap by its own width
    (``[0, 8]`` becomes ``[171, 8]``, ``[172, 179]`` becomes ``[172, 7]``), but never into
    another object's hue range in the same file. The full circle ``[0, 179]`` is left alone.
    To keep a range on one side of the wrap, start it at 1 (or end it at 178).
    """
    notes: list[str] = []
    objects = dict(camera.objects)
    for name, spec in camera.objects.items():
        lo, hi = spec.hsv_low[0], spec.hsv_high[0]
        if lo > hi or (lo == 0 and hi == HUE_BINS - 1) or (lo != 0 and hi != HUE_BINS - 1):
            continue
        # other objects' hues, and the range's own (a range over half the circle would
        # otherwise wrap round onto itself)
        taken = set().union(
            *(_hue_set(o.hsv_low[0], o.hsv_high[0]) for o in camera.objects.values())
        )
        width = hi - lo + 1
        # the hues past the wrap, nearest first: 179, 178, ... below 0; 0, 1, ... above 179
        ext = [HUE_BINS - 1 - k for k in range(width)] if lo == 0 else list(range(width))
        kept = 0
        for h in ext:
            if h in taken:
                break
            kept += 1
        side = "0" if lo == 0 else "179"
        if kept == 0:
            notes.append(
                f"{name}: hue range {lo}..{hi} touches hue {side} but the hues across the wrap "
                f"belong to another object, so it is not wrapped; a red object may be seen only "
                f"in part"
            )
            continue
        new_lo, new_hi = (HUE_BINS - kept, hi) if lo == 0 else (lo, kept - 1)
        capped = " (stopped short of another object's hues)" if kept < width else ""
        notes.append(
            f"{name}: hue range {lo}..{hi} touches hue {side}, so it is taken across the wrap "
            f"as {new_lo}..{new_hi}{capped}; write hsv_low[0] = {new_lo} and hsv_high[0] = "
            f"{new_hi} to say so, or keep the range off {side} to stop it wrapping"
        )
        objects[name] = spec.model_copy(
            update={
                "hsv_low": (new_lo, spec.hsv_low[1], spec.hsv_low[2]),
                "hsv_high": (new_hi, spec.hsv_high[1], spec.hsv_high[2]),
            }
        )
    if not notes:
        return camera, ()
    return camera.model_copy(update={"objects": objects}), tuple(notes)
