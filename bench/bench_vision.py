"""Cost of rendering the simulator's four RGB-D cameras (the workspace scan's input in sim).

``render_rig`` ray-casts every pixel of four 1280x720 views (table, chessboard, targets,
supersampled cubes) and then applies the camera effects (blur, gain, noise, depth noise and
dropout). Its CPU time, best of several runs, is what the test suite once asserted (under
1.5 s); here it is only measured.

Beside it, a machine reference measured in the same run: the same amount of pixel work without
a scene, four 1280x720 colour frames and depth images through OpenCV's blur and noise and the
uint8/uint16 conversions. A slow figure on a slow or busy machine shows in both; the ratio of
the two is what a change to the renderer moves.

    .venv/bin/python -m bench --only vision [--quick]
"""

from __future__ import annotations

import time
from collections.abc import Callable

import cv2
import numpy as np

from app.core.scene import Scene
from app.vision.synthetic import default_rig, render_rig


def _best(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Best CPU time and best wall time of ``repeats`` calls, after one warm-up call."""
    fn()
    cpu, wall = [], []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return min(cpu), min(wall)


def _reference(width: int, height: int, count: int) -> Callable[[], object]:
    """Pixel work of ``count`` frames with no scene: blur, gain, noise, rounding, depth."""

    def frames() -> object:
        out = []
        for k in range(count):
            cv2.setRNGSeed(k + 1)
            img = np.full((height, width, 3), 128.0, dtype=np.float32)
            img = np.asarray(cv2.GaussianBlur(img, (0, 0), 0.8), dtype=np.float32)
            img *= np.float32(1.05)
            noise = np.empty_like(img)
            cv2.randn(noise, np.zeros(3), np.full(3, 2.0))
            img += noise
            np.clip(img, 0, 255, out=img)
            z = np.full((height, width), 700.0, dtype=np.float32)
            dz = np.empty_like(z)
            cv2.randn(dz, np.zeros(1), np.ones(1))
            z += dz
            out.append((np.rint(img).astype(np.uint8), np.rint(z).astype(np.uint16)))
        return out

    return frames


def run(*, quick: bool = False) -> list[tuple[str, str]]:
    repeats = 2 if quick else 5
    scene = Scene()
    cams = default_rig(table_z=scene.table_z)
    cam = cams[0]
    render_cpu, render_wall = _best(lambda: render_rig(scene, seed=0), repeats)
    ref_cpu, ref_wall = _best(_reference(cam.width, cam.height, len(cams)), repeats)
    head = (
        f"rendering {len(cams)} cameras ({cam.width}x{cam.height} RGB + depth), best of {repeats}"
    )
    return [
        (f"{head}: CPU / wall", f"{render_cpu:.2f} / {render_wall:.2f} s (target CPU < 1.5 s)"),
        (
            f"machine reference: the same {len(cams)} frames' blur, noise and rounding, no scene",
            f"{ref_cpu:.3f} / {ref_wall:.3f} s",
        ),
        ("rendering over the reference, CPU", f"{render_cpu / ref_cpu:.1f}x"),
    ]


if __name__ == "__main__":
    for label, value in run():
        print(f"{label:<78} {value}")
