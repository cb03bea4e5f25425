"""Measure the scan's accuracy on simulated layouts (``sgm vision accuracy-sim``).

Random layouts within |x|, |y| <= 0.25 m (clear of the board, cubes turned at random), the
four simulated cameras, scanned with and without depth; reports the worst and mean errors
against the truth, and the calibration's reprojection and pose errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.core.scene import Scene
from app.vision.geometry import rotation_angle_deg
from app.vision.scan import ScanResult, inputs_from, locate
from app.vision.synthetic import SimBoard, render_rig


@dataclass(frozen=True)
class AccuracyReport:
    """Errors in millimetres (xy: horizontal distance; z: of the detected face)."""

    layouts: int
    xy_max_mm: float
    xy_mean_mm: float
    xy_max_no_depth_mm: float
    z_max_mm: float  # with depth
    z_mean_mm: float
    reprojection_max_px: float
    camera_position_max_mm: float
    camera_rotation_max_deg: float
    missing: int  # objects not found, summed over layouts and both modes

    def lines(self) -> list[str]:
        return [
            f"layouts: {self.layouts} x 4 cameras, 2 cubes + 2 targets each",
            f"xy error: max {self.xy_max_mm:.2f} mm, mean {self.xy_mean_mm:.2f} mm (with depth); "
            f"max {self.xy_max_no_depth_mm:.2f} mm (colour only)",
            f"z error (depth): max {self.z_max_mm:.2f} mm, mean {self.z_mean_mm:.2f} mm",
            f"calibration: reprojection max {self.reprojection_max_px:.3f} px, camera position "
            f"max {self.camera_position_max_mm:.2f} mm, rotation max "
            f"{self.camera_rotation_max_deg:.3f} deg",
            f"objects missing: {self.missing}",
        ]


def random_layout(
    rng: np.random.Generator, scene: Scene, *, board: SimBoard | None = None
) -> Scene:
    """Objects at random within |x|, |y| <= 0.25 m, clear of the board and of each other.

    Cubes keep 5 cm from the board's paper so they cannot hide its corners from a camera.
    """
    board = board or SimBoard()
    hx, hy = board.paper_half_extent()
    cx, cy = board.center_xy
    placed: dict[str, tuple[float, float]] = {}
    wanted = [(o.name, 0.05) for o in scene.items]
    wanted += [(o.name, scene.target_radius + 0.01) for o in scene.targets]
    for name, clearance in wanted:
        for _ in range(10_000):
            x, y = (float(v) for v in rng.uniform(-0.25, 0.25, size=2))
            if abs(x - cx) < hx + clearance and abs(y - cy) < hy + clearance:
                continue
            if all(np.hypot(x - px, y - py) >= 0.09 for px, py in placed.values()):
                placed[name] = (x, y)
                break
        else:
            raise RuntimeError("could not place the objects; is the workspace too small?")
    return scene.with_positions(placed)


def truth(scene: Scene) -> dict[str, NDArray[np.float64]]:
    """Where each object's detected face is: cube top-face centre, target centre."""
    out = {o.name: np.array([*o.xy, scene.table_z - scene.cube_size]) for o in scene.items}
    out.update({o.name: np.array([*o.xy, scene.table_z]) for o in scene.targets})
    return out


def _errors(result: ScanResult, scene: Scene) -> list[tuple[float, float]]:
    t = truth(scene)
    out = []
    for name, xyz in result.positions().items():
        d = np.asarray(xyz) - t[name]
        out.append((1000 * float(np.hypot(d[0], d[1])), 1000 * abs(float(d[2]))))
    return out


def measure_accuracy(*, layouts: int = 10, seed: int = 0) -> AccuracyReport:
    """Scan ``layouts`` random layouts (the first is the default one) and collect errors."""
    rng = np.random.default_rng(seed)
    base = Scene()
    xy, xy_nd, z, reproj, cam_pos, cam_rot = [], [], [], [], [], []
    missing = 0
    for k in range(layouts):
        scene = base if k == 0 else random_layout(rng, base)
        yaws = {o.name: float(rng.uniform(0, np.pi / 2)) for o in scene.items} if k else {}
        views = render_rig(scene, seed=int(rng.integers(2**31)), yaws=yaws)
        for use_depth in (True, False):
            result = locate(inputs_from(views, use_depth=use_depth))
            missing += len(result.missing)
            errs = _errors(result, scene)
            if use_depth:
                xy += [e[0] for e in errs]
                z += [e[1] for e in errs]
                for v, rep in zip(views, result.cameras, strict=True):
                    est, true = rep.calibration.base_T_cam, v.camera.base_T_cam
                    reproj.append(rep.reprojection_error_px)
                    cam_pos.append(1000 * float(np.linalg.norm(est[:3, 3] - true[:3, 3])))
                    cam_rot.append(rotation_angle_deg(est[:3, :3], true[:3, :3]))
            else:
                xy_nd += [e[0] for e in errs]
    return AccuracyReport(
        layouts=layouts,
        xy_max_mm=max(xy),
        xy_mean_mm=float(np.mean(xy)),
        xy_max_no_depth_mm=max(xy_nd),
        z_max_mm=max(z),
        z_mean_mm=float(np.mean(z)),
        reprojection_max_px=max(reproj),
        camera_position_max_mm=max(cam_pos),
        camera_rotation_max_deg=max(cam_rot),
        missing=missing,
    )
