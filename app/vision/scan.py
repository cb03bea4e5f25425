"""Workspace scan service: calibrate each camera, find each object, fuse, report.

Pure functions over in-memory inputs (camera file model or bytes, encoded image bytes or
arrays), so the CLI and the REST API share them. Typical use::

    result = locate([CameraInput.from_bytes(cam_json, png, depth_png, name="cam_1"), ...])
    scene = apply_to_scene(scene, result)

No silent wrong answers: every located object carries an uncertainty from the evidence (see
:mod:`app.vision.positioning` and :mod:`app.vision.fusion`). One whose uncertainty exceeds
the target (3 mm in xy, 5 mm in z) is *uncertain*: listed apart with the reason, left out of
``positions()`` and so never moved into the scene; one that no camera sees usably is
*missing*, also with the reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.core.scene import Scene
from app.vision.annotate import annotate
from app.vision.calibration import Calibration, calibrate
from app.vision.camera_file import (
    CameraFile,
    dumps_compact,
    parse_camera_file,
    resolve_hue_ranges,
)
from app.vision.detection import Blob, find_blob, to_hsv
from app.vision.errors import ImageReadError, VisionError
from app.vision.fusion import FusedPosition, fuse
from app.vision.images import decode_depth, decode_image
from app.vision.positioning import CameraEstimate, estimate_position
from app.vision.synthetic import RenderedView, render_rig

F64 = NDArray[np.float64]

TARGET_XY_M = 0.003  # the scan's accuracy target in x and y
TARGET_Z_M = 0.005  # and in z (the detected face)

__all__ = [
    "CameraInput",
    "CameraReport",
    "Detection",
    "ScanResult",
    "annotate",
    "apply_to_scene",
    "locate",
    "scan_simulated",
]


@dataclass(frozen=True)
class CameraInput:
    """One camera's inputs: its camera file, colour image and optional aligned depth."""

    camera: CameraFile
    image: bytes | NDArray[np.uint8]
    depth: bytes | NDArray[np.uint16] | None = None
    name: str = "camera"

    @classmethod
    def from_bytes(
        cls,
        camera_json: bytes | str,
        image: bytes,
        depth: bytes | None = None,
        *,
        name: str = "camera",
    ) -> CameraInput:
        """Parse the camera file too (raises ``CameraFileError`` naming the bad field)."""
        return cls(
            camera=parse_camera_file(camera_json, source=f"camera file of {name}"),
            image=image,
            depth=depth,
            name=name,
        )


@dataclass(frozen=True)
class Detection:
    """What one camera made of one object."""

    blob: Blob | None
    estimate: CameraEstimate | None
    status: str  # "used", "outlier", "not seen" or why the view was rejected


@dataclass(frozen=True)
class CameraReport:
    """One camera's calibration and detections (kept for drawing and diagnostics)."""

    name: str
    camera: CameraFile
    calibration: Calibration
    detections: dict[str, Detection]

    @property
    def reprojection_error_px(self) -> float:
        return self.calibration.reprojection_error_px

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name,
            "reprojection_error_px": round(self.reprojection_error_px, 4),
            "position_m": [round(float(v), 5) for v in self.calibration.base_T_cam[:3, 3]],
            "objects": {k: d.status for k, d in self.detections.items()},
        }
        notes = {
            k: d.estimate.depth_note
            for k, d in self.detections.items()
            if d.estimate is not None and d.estimate.depth_note
        }
        if notes:
            out["depth_notes"] = notes
        return out


@dataclass(frozen=True)
class ScanResult:
    """Located objects (base frame, metres), per-camera reports and what was not found.

    ``objects`` holds every located object, confident or not; ``uncertain`` names those whose
    uncertainty exceeds the target, with the reason, and ``positions()`` leaves them out.
    """

    objects: dict[str, FusedPosition]
    cameras: list[CameraReport]
    missing: list[str] = field(default_factory=list)
    uncertain: dict[str, str] = field(default_factory=dict)
    missing_reasons: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)  # e.g. an ambiguous hue range
    target_xy_m: float = TARGET_XY_M
    target_z_m: float = TARGET_Z_M

    def positions(self) -> dict[str, tuple[float, float, float]]:
        """Each confidently located object's x, y and the z of its detected face."""
        return {
            k: (float(p.position[0]), float(p.position[1]), float(p.position[2]))
            for k, p in self.objects.items()
            if k not in self.uncertain
        }

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict, as printed by ``sgm vision locate --json``."""

        def xyz(p: FusedPosition) -> list[float]:
            return [round(float(v), 6) for v in p.position]

        return {
            "objects": {k: xyz(p) for k, p in self.objects.items() if k not in self.uncertain},
            "uncertain": {
                k: {
                    "position": xyz(self.objects[k]),
                    "uncertainty_mm": _uncertainty_mm(self.objects[k]),
                    "reason": reason,
                }
                for k, reason in self.uncertain.items()
            },
            "missing": list(self.missing),
            "missing_reasons": dict(self.missing_reasons),
            "warnings": list(self.warnings),
            "target_mm": {"xy": 1000 * self.target_xy_m, "z": 1000 * self.target_z_m},
            "cameras": [c.to_json() for c in self.cameras],
            "details": {
                k: {
                    "uncertainty_mm": _uncertainty_mm(p),
                    "uncertain": k in self.uncertain,
                    "cameras_used": [self.cameras[i].name for i in p.used],
                    "cameras_dropped": [self.cameras[i].name for i in p.dropped],
                    "spread_mm": round(1000 * p.spread_m, 3),
                    "z_from_depth": p.z_from_depth,
                    "views": {
                        self.cameras[i].name: _view_json(self.cameras[i].detections[k])
                        for i in (*p.used, *p.dropped)
                    },
                }
                for k, p in self.objects.items()
            },
        }

    def dumps(self) -> str:
        return dumps_compact(self.to_json())


def _finite_round(v: float, nd: int) -> float | None:
    return round(v, nd) if np.isfinite(v) else None


def _uncertainty_mm(p: FusedPosition) -> dict[str, float | None]:
    return {
        "xy": _finite_round(1000 * p.xy_uncertainty_m, 2),
        "z": _finite_round(1000 * p.z_uncertainty_m, 2),
    }


def _view_json(d: Detection) -> dict[str, Any]:
    """One camera's evidence on one object: its own uncertainty and the blob's overlap with
    the fitted model silhouette (1 = the whole object, nothing else)."""
    e = d.estimate
    if e is None:
        return {}
    return {
        "uncertainty_xy_mm": _finite_round(1000 * e.xy_uncertainty_m, 2),
        "blob_overlap": _finite_round(e.overlap, 3),
        "limited_by": e.uncertainty_note,
    }


def _scan_camera(
    cam: CameraInput,
) -> tuple[CameraReport, list[tuple[str, CameraEstimate]], tuple[str, ...]]:
    image = decode_image(cam.image, name=cam.name)
    size = cam.camera.image_size
    if size is not None and (image.shape[1], image.shape[0]) != tuple(size):
        raise ImageReadError(
            f"image {cam.name} is {image.shape[1]}x{image.shape[0]} but its camera file says "
            f"image_size {size[0]}x{size[1]}; use the image the camera was calibrated for"
        )
    depth = None
    if cam.depth is not None:
        depth = decode_depth(cam.depth, name=f"{cam.name} depth", shape=image.shape[:2])
    cal = calibrate(image, cam.camera, image_name=cam.name)
    hsv = to_hsv(image)
    resolved, notes = resolve_hue_ranges(cam.camera)
    detections: dict[str, Detection] = {}
    estimates: list[tuple[str, CameraEstimate]] = []
    for obj_name, spec in resolved.objects.items():
        blob = find_blob(hsv, spec)
        if blob is None:
            detections[obj_name] = Detection(blob=None, estimate=None, status="not seen")
            continue
        est = estimate_position(blob, spec, cal, cam.camera, depth_m=depth)
        detections[obj_name] = Detection(blob=blob, estimate=est, status=est.rejected or "seen")
        estimates.append((obj_name, est))
    report = CameraReport(name=cam.name, camera=cam.camera, calibration=cal, detections=detections)
    return report, estimates, notes


def locate(
    cameras: Sequence[CameraInput],
    *,
    target_xy_m: float = TARGET_XY_M,
    target_z_m: float = TARGET_Z_M,
) -> ScanResult:
    """Locate every object listed in any camera file.

    An object no camera sees (or only sees cut off or with an implausible blob) is listed in
    ``missing``, one whose uncertainty exceeds ``target_xy_m`` or ``target_z_m`` in
    ``uncertain``, each with the reason; the others are located.

    Raises:
        VisionError: a camera file, image or depth is unusable, or a board is not found; the
            message names the camera and what to fix.
    """
    if not cameras:
        raise VisionError("no cameras given: need at least one camera file with its image")
    if not (target_xy_m > 0 and target_z_m > 0):
        raise ValueError("target_xy_m and target_z_m must be positive")
    reports: list[CameraReport] = []
    per_object: dict[str, list[tuple[int, CameraEstimate]]] = {}
    names: list[str] = []
    notes: dict[str, list[str]] = {}
    for idx, cam in enumerate(cameras):
        report, estimates, cam_notes = _scan_camera(cam)
        reports.append(report)
        for note in cam_notes:
            notes.setdefault(note, []).append(cam.name)
        for obj_name in cam.camera.objects:
            if obj_name not in names:
                names.append(obj_name)
        for obj_name, est in estimates:
            per_object.setdefault(obj_name, []).append((idx, est))
    objects: dict[str, FusedPosition] = {}
    uncertain: dict[str, str] = {}
    for obj_name in names:
        fused = fuse(per_object.get(obj_name, []))
        if fused is None:
            continue
        objects[obj_name] = fused
        for i in fused.used:
            _set_status(reports[i], obj_name, "used")
        for i in fused.dropped:
            _set_status(reports[i], obj_name, "outlier")
        reason = _doubt(fused, reports, target_xy_m=target_xy_m, target_z_m=target_z_m)
        if reason is not None:
            uncertain[obj_name] = reason
    missing = [n for n in names if n not in objects]
    return ScanResult(
        objects=objects,
        cameras=reports,
        missing=missing,
        uncertain=uncertain,
        missing_reasons={n: _why_missing(n, reports) for n in missing},
        warnings=[f"camera file of {', '.join(c)}: {n}" for n, c in notes.items()],
        target_xy_m=target_xy_m,
        target_z_m=target_z_m,
    )


def _doubt(
    fused: FusedPosition,
    reports: Sequence[CameraReport],
    *,
    target_xy_m: float,
    target_z_m: float,
) -> str | None:
    """Why the evidence cannot support the target, or None when it can."""
    parts = []
    if not fused.xy_uncertainty_m <= target_xy_m:
        why = fused.uncertainty_note
        if fused.uncertainty_camera is not None:
            why = f"{reports[fused.uncertainty_camera].name}: {why}"
        size = (
            f"±{1000 * fused.xy_uncertainty_m:.1f} mm in xy"
            if np.isfinite(fused.xy_uncertainty_m)
            else "no bound in xy"
        )
        parts.append(f"{size}, over the {1000 * target_xy_m:g} mm target ({why})")
    if not fused.z_uncertainty_m <= target_z_m:
        parts.append(
            f"±{1000 * fused.z_uncertainty_m:.1f} mm in z, over the {1000 * target_z_m:g} mm "
            f"target (the cameras' face heights disagree or differ from height_m)"
        )
    return "; ".join(parts) or None


def _why_missing(name: str, reports: Sequence[CameraReport]) -> str:
    seen = [(r.name, r.detections[name].status) for r in reports if name in r.detections]
    if all(status == "not seen" for _, status in seen):
        return "not seen by any camera (check the object's hsv range and that it is in view)"
    return "; ".join(f"{cam}: {status}" for cam, status in seen)


def _set_status(report: CameraReport, name: str, status: str) -> None:
    d = report.detections[name]
    report.detections[name] = Detection(blob=d.blob, estimate=d.estimate, status=status)


def apply_to_scene(scene: Scene, result: ScanResult) -> Scene:
    """The scene with every confidently located item/target moved to its scanned xy; the rest
    (objects missing or uncertain, names the scene does not have) is left as it was."""
    known = {o.name for o in (*scene.items, *scene.targets)}
    moved = {k: (xyz[0], xyz[1]) for k, xyz in result.positions().items() if k in known}
    return scene.with_positions(moved)


def scan_simulated(
    scene: Scene, *, seed: int = 0, use_depth: bool = True
) -> tuple[ScanResult, list[RenderedView]]:
    """Render the simulated four-camera rig looking at ``scene`` and scan it."""
    views = render_rig(scene, seed=seed)
    return locate(inputs_from(views, use_depth=use_depth)), views


def inputs_from(views: Sequence[RenderedView], *, use_depth: bool = True) -> list[CameraInput]:
    """The scan's inputs from rendered simulator views."""
    return [
        CameraInput(
            camera=v.camera_file,
            image=v.image,
            depth=v.depth_mm if use_depth else None,
            name=v.camera.name,
        )
        for v in views
    ]
