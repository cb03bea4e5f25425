"""Draw a scan's detections over a camera image, for the experimenter page."""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from app.vision.geometry import project
from app.vision.images import decode_image

if TYPE_CHECKING:  # runtime import would be circular: scan re-exports annotate
    from app.vision.scan import ScanResult

U8 = NDArray[np.uint8]

_STATUS_BGR = {"used": (60, 200, 60), "outlier": (0, 160, 255), "seen": (60, 200, 60)}
_REJECTED_BGR = (40, 40, 230)
_UNCERTAIN_BGR = (0, 200, 255)  # amber: located, but not to the target
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def annotate(image: bytes | U8, result: ScanResult, *, camera: int = 0) -> bytes:
    """PNG bytes of camera ``camera``'s image with the board axes, each blob's outline
    (green used, orange outlier, red rejected), the model silhouette at the camera's own
    estimate (thin white) and the fused positions (crosses with their xy and uncertainty in
    mm; amber and marked when the position is uncertain)."""
    report = result.cameras[camera]
    img = decode_image(image, name=report.name).copy()
    cf, cal = report.camera, report.calibration
    k, dist = cf.intrinsics.matrix(), cf.intrinsics.dist_array()
    rvec, _ = cv2.Rodrigues(cal.cam_T_board[:3, :3])
    cv2.drawFrameAxes(img, k, dist, rvec, cal.cam_T_board[:3, 3], 3 * cf.board.square_m, 2)
    for name, det in report.detections.items():
        if det.blob is None:
            continue
        color = _STATUS_BGR.get(det.status, _REJECTED_BGR)
        cv2.polylines(img, [np.rint(det.blob.hull).astype(np.int32)], True, color, 2, cv2.LINE_AA)
        if det.estimate is not None and det.estimate.silhouette_px is not None:
            sil = np.rint(det.estimate.silhouette_px).astype(np.int32)
            cv2.polylines(img, [sil], True, (255, 255, 255), 1, cv2.LINE_AA)
        x0, y0 = (int(v) for v in det.blob.hull.min(axis=0))
        _label(img, f"{name}: {det.status}", (x0, max(y0 - 8, 14)), color)
    for name, fused in result.objects.items():
        uv = project(cal.cam_T_base, fused.position, cf.intrinsics)[0]
        if not np.all(np.isfinite(uv)):
            continue
        u, v = (round(float(c)) for c in uv)
        doubt = name in result.uncertain
        color = _UNCERTAIN_BGR if doubt else (255, 0, 255)
        cv2.drawMarker(img, (u, v), color, cv2.MARKER_CROSS, 14, 2, cv2.LINE_AA)
        x, y = (1000 * fused.position[:2]).round(1)
        pm = 1000 * fused.xy_uncertainty_m
        text = f"{name} ({x:+.1f}, {y:+.1f}) +/-{pm:.1f} mm" + (" UNCERTAIN" if doubt else "")
        _label(img, text, (u + 10, v + 18), color)
    header = f"{report.name}  reprojection {report.reprojection_error_px:.3f} px"
    if result.missing:
        header += "  missing: " + ", ".join(result.missing)
    if result.uncertain:
        header += "  uncertain: " + ", ".join(result.uncertain)
    _label(img, header, (10, 26), (255, 255, 255))
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover
        raise RuntimeError("PNG encoding failed")
    return bytes(buf.tobytes())


def _label(img: U8, text: str, org: tuple[int, int], color: tuple[int, int, int]) -> None:
    cv2.putText(img, text, org, _FONT, 0.55, (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(img, text, org, _FONT, 0.55, color, 1, cv2.LINE_AA)
