"""Measure the scan's accuracy on simulated layouts (``sgm vision accuracy-sim``).

Random layouts within |x|, |y| <= 0.25 m (clear of the board, cubes turned at random), the
four simulated cameras, scanned with and without depth; reports the worst and mean errors
against the truth, and the calibration's reprojection and pose errors.

Each layout is also rendered once more with one red object (a cube or a target, in turn)
whose hue sits just below or above the wrap at 0/179 and whose camera-file range is written
the way people write red by hand (``[0, 8]``, ``[172, 179]`` or the wrapped ``[172, 8]``),
since that is where hue ranges go wrong. Over every scan it counts the positions reported
as confident but off by more than the target (there should be none), the uncertain ones,
and how the reported uncertainties compare with the true errors.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from app.core.scene import Scene, SceneObject
from app.vision.geometry import rotation_angle_deg
from app.vision.scan import ScanResult, inputs_from, locate
from app.vision.synthetic import RenderedView, SimBoard, render_rig

# Reds on both sides of the hue wrap (OpenCV hue 176, 177, 0, 2, 3) and the ranges people
# write for red by hand: touching 0, touching 179, and wrapped explicitly.
RED_SHADES = ("#d8203a", "#d6283c", "#d62728", "#d63228", "#d63c28")
RED_RANGES: tuple[tuple[tuple[int, int, int], tuple[int, int, int]], ...] = (
    ((0, 120, 90), (8, 255, 255)),
    ((172, 120, 90), (179, 255, 255)),
    ((172, 120, 90), (8, 255, 255)),
)
_NOT_RED = "#9467bd"  # purple, for the default red cube while a target is the red object


@dataclass(frozen=True)
class AccuracyReport:
    """Errors in millimetres (xy: horizontal distance; z: of the detected face).

    The error figures are over confidently located objects (what a user gets); ``uncertain``
    and ``confident_over_target`` count over every scan, both modes and the red pass.
    """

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
    red_xy_max_mm: float  # the red pass, with depth
    red_xy_mean_mm: float
    red_missing: int
    uncertain: int  # objects flagged uncertain
    confident_over_target: int  # confident but off by more than the target: silent errors
    uncertainty_xy_max_mm: float  # largest uncertainty reported for a confident position
    uncertainty_xy_mean_mm: float
    error_to_uncertainty_max: float  # worst true error / reported uncertainty (<= 1: covered)

    def lines(self) -> list[str]:
        return [
            f"layouts: {self.layouts} x 4 cameras, 2 cubes + 2 targets each, "
            f"plus the same layouts with a red object ranged by hand",
            f"xy error: max {self.xy_max_mm:.2f} mm, mean {self.xy_mean_mm:.2f} mm (with depth); "
            f"max {self.xy_max_no_depth_mm:.2f} mm (colour only)",
            f"z error (depth): max {self.z_max_mm:.2f} mm, mean {self.z_mean_mm:.2f} mm",
            f"red objects (hue 176..3, hand-written ranges): xy max {self.red_xy_max_mm:.2f} mm, "
            f"mean {self.red_xy_mean_mm:.2f} mm; missing {self.red_missing}",
            f"calibration: reprojection max {self.reprojection_max_px:.3f} px, camera position "
            f"max {self.camera_position_max_mm:.2f} mm, rotation max "
            f"{self.camera_rotation_max_deg:.3f} deg",
            f"uncertainty (xy, confident positions): max {self.uncertainty_xy_max_mm:.2f} mm, "
            f"mean {self.uncertainty_xy_mean_mm:.2f} mm; worst error / uncertainty "
            f"{self.error_to_uncertainty_max:.2f}",
            f"objects missing: {self.missing}; uncertain: {self.uncertain}; "
            f"confident but over the target: {self.confident_over_target}",
        ]


def with_hsv_range(
    views: list[RenderedView],
    name: str,
    *,
    hsv_low: tuple[int, int, int],
    hsv_high: tuple[int, int, int],
) -> list[RenderedView]:
    """The views with one object's HSV range in every camera file replaced (as a user who
    writes the range by hand would have it)."""
    out = []
    for v in views:
        objects = dict(v.camera_file.objects)
        if name not in objects:
            raise ValueError(f"no object {name!r} in the camera file of {v.camera.name}")
        objects[name] = objects[name].model_copy(update={"hsv_low": hsv_low, "hsv_high": hsv_high})
        out.append(replace(v, camera_file=v.camera_file.model_copy(update={"objects": objects})))
    return out


def red_variant(scene: Scene, k: int) -> tuple[Scene, str]:
    """Layout ``k``'s red pass: the scene with exactly one red object (the cube ``item_1``
    for even ``k``, the target ``target_1`` for odd ``k``) in a shade that cycles through
    ``RED_SHADES``; returns the scene and the red object's name."""
    shade = RED_SHADES[k % len(RED_SHADES)]
    red = "item_1" if k % 2 == 0 else "target_1"

    def paint(o: SceneObject) -> SceneObject:
        if o.name == red:
            return o.model_copy(update={"color": shade})
        if o.name == "item_1":
            return o.model_copy(update={"color": _NOT_RED})
        return o

    return (
        scene.model_copy(
            update={
                "items": tuple(paint(o) for o in scene.items),
                "targets": tuple(paint(o) for o in scene.targets),
            }
        ),
        red,
    )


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


def _errors(result: ScanResult, scene: Scene) -> dict[str, tuple[float, float]]:
    """xy and z error (mm) of every located object, confident or not."""
    t = truth(scene)
    out = {}
    for name, fused in result.objects.items():
        d = fused.position - t[name]
        out[name] = (1000 * float(np.hypot(d[0], d[1])), 1000 * abs(float(d[2])))
    return out


@dataclass
class _Tally:
    """Over every scan: confident/uncertain counts and how uncertainties meet the errors."""

    uncertain: int = 0
    over_target: int = 0
    u_xy: list[float] | None = None
    ratio_max: float = 0.0

    def add(self, result: ScanResult, errs: dict[str, tuple[float, float]]) -> None:
        self.u_xy = self.u_xy or []
        self.uncertain += len(result.uncertain)
        for name, (exy, ez) in errs.items():
            fused = result.objects[name]
            self.ratio_max = max(self.ratio_max, exy / (1000 * fused.xy_uncertainty_m))
            if name in result.uncertain:
                continue
            self.u_xy.append(1000 * fused.xy_uncertainty_m)
            if exy > 1000 * result.target_xy_m or ez > 1000 * result.target_z_m:
                self.over_target += 1


def measure_accuracy(*, layouts: int = 10, seed: int = 0) -> AccuracyReport:
    """Scan ``layouts`` random layouts (the first is the default one) and collect errors."""
    if layouts < 1:
        raise ValueError("layouts must be at least 1")
    rng = np.random.default_rng(seed)
    base = Scene()
    xy, xy_nd, z, reproj, cam_pos, cam_rot, red_xy = [], [], [], [], [], [], []
    missing = red_missing = 0
    tally = _Tally()
    for k in range(layouts):
        scene = base if k == 0 else random_layout(rng, base)
        yaws = {o.name: float(rng.uniform(0, np.pi / 2)) for o in scene.items} if k else {}
        views = render_rig(scene, seed=int(rng.integers(2**31)), yaws=yaws)
        for use_depth in (True, False):
            result = locate(inputs_from(views, use_depth=use_depth))
            missing += len(result.missing)
            errs = _errors(result, scene)
            tally.add(result, errs)
            confident = [e for n, e in errs.items() if n not in result.uncertain]
            if use_depth:
                xy += [e[0] for e in confident]
                z += [e[1] for e in confident]
                for v, rep in zip(views, result.cameras, strict=True):
                    est, true = rep.calibration.base_T_cam, v.camera.base_T_cam
                    reproj.append(rep.reprojection_error_px)
                    cam_pos.append(1000 * float(np.linalg.norm(est[:3, 3] - true[:3, 3])))
                    cam_rot.append(rotation_angle_deg(est[:3, :3], true[:3, :3]))
            else:
                xy_nd += [e[0] for e in confident]
        red_scene, red = red_variant(scene, k)
        lo, hi = RED_RANGES[k % len(RED_RANGES)]
        red_views = with_hsv_range(
            render_rig(red_scene, seed=int(rng.integers(2**31)), yaws=yaws),
            red,
            hsv_low=lo,
            hsv_high=hi,
        )
        result = locate(inputs_from(red_views))
        errs = _errors(result, red_scene)
        tally.add(result, errs)
        red_missing += int(red in result.missing)
        if red in errs and red not in result.uncertain:
            red_xy.append(errs[red][0])
    u_xy = tally.u_xy or [float("nan")]
    return AccuracyReport(
        layouts=layouts,
        xy_max_mm=max(xy, default=float("nan")),
        xy_mean_mm=float(np.mean(xy)) if xy else float("nan"),
        xy_max_no_depth_mm=max(xy_nd, default=float("nan")),
        z_max_mm=max(z, default=float("nan")),
        z_mean_mm=float(np.mean(z)) if z else float("nan"),
        reprojection_max_px=max(reproj),
        camera_position_max_mm=max(cam_pos),
        camera_rotation_max_deg=max(cam_rot),
        missing=missing,
        red_xy_max_mm=max(red_xy, default=float("nan")),
        red_xy_mean_mm=float(np.mean(red_xy)) if red_xy else float("nan"),
        red_missing=red_missing,
        uncertain=tally.uncertain,
        confident_over_target=tally.over_target,
        uncertainty_xy_max_mm=max(u_xy),
        uncertainty_xy_mean_mm=float(np.mean(u_xy)),
        error_to_uncertainty_max=tally.ratio_max,
    )
