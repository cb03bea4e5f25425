"""A whole workspace scan as one picklable job: decode, locate, annotate.

Decoding four 1280x720 images and fitting the board holds the interpreter for about a second,
so the console runs this in a worker process (app.api.offload) with only bytes in and out; the
server then moves the scene (a few microseconds) and keeps the annotated PNGs to serve.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from app.core.scene import Scene
from app.vision.scan import CameraInput, ScanResult, annotate, locate, scan_simulated


@dataclass(frozen=True)
class ScanDone:
    """The scan's result and each camera's annotated image (PNG bytes)."""

    result: ScanResult
    images: list[bytes]


def scan_uploads(
    cameras: Sequence[bytes],
    images: Sequence[bytes],
    depths: Sequence[bytes] | None,
    names: Sequence[str],
) -> ScanDone:
    """Locate the objects in uploaded camera files and images (VisionError when it cannot)."""
    inputs = [
        CameraInput.from_bytes(cameras[i], images[i], depths[i] if depths else None, name=names[i])
        for i in range(len(cameras))
    ]
    result = locate(inputs)
    return ScanDone(result, [annotate(img, result, camera=i) for i, img in enumerate(images)])


def scan_rig(scene: Scene, seed: int) -> ScanDone:
    """Render the simulator's four cameras of ``scene`` and scan them."""
    result, views = scan_simulated(scene, seed=seed)
    pngs = [v.image_png() for v in views]
    return ScanDone(result, [annotate(img, result, camera=i) for i, img in enumerate(pngs)])
