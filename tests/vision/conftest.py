"""Shared fixtures for the vision tests: the default scene rendered once, and ``kit``, the
helpers (truths, inputs, accuracy checks, random layouts) as a fixture so the test modules
need no import path tricks."""

from __future__ import annotations

from collections.abc import Sequence
from types import SimpleNamespace

import numpy as np
import pytest
from numpy.typing import NDArray

from app.sim.cameras import RenderedView, SimBoard, render_rig
from app.sim.scene import Scene
from app.vision.scan import CameraInput, ScanResult

XY_TOL_M = 0.003
Z_TOL_M = 0.005


def truth(scene: Scene) -> dict[str, NDArray[np.float64]]:
    """Where each object's detected face is: cube top-face centre, target centre."""
    out = {o.name: np.array([*o.xy, scene.table_z - scene.cube_size]) for o in scene.items}
    out.update({o.name: np.array([*o.xy, scene.table_z]) for o in scene.targets})
    return out


def inputs(views: Sequence[RenderedView], *, depth: bool = True) -> list[CameraInput]:
    return [
        CameraInput(
            camera=v.camera_file,
            image=v.image,
            depth=v.depth_mm if depth else None,
            name=v.camera.name,
        )
        for v in views
    ]


def errors_mm(result: ScanResult, scene: Scene) -> dict[str, tuple[float, float]]:
    """Per located object: xy error (norm) and |z error|, in mm."""
    t = truth(scene)
    out = {}
    for name, xyz in result.positions().items():
        d = np.asarray(xyz) - t[name]
        out[name] = (
            round(1000 * float(np.hypot(d[0], d[1])), 3),
            round(1000 * abs(float(d[2])), 3),
        )
    return out


def assert_accurate(result: ScanResult, scene: Scene, *, check_z: bool, label: str = "") -> None:
    errs = errors_mm(result, scene)
    msg = f"{label} errors (xy mm, z mm): {errs}; missing {result.missing}"
    assert not result.missing, msg
    assert set(errs) == set(truth(scene)), msg
    for exy, ez in errs.values():
        assert exy <= 1000 * XY_TOL_M, msg
        if check_z:
            assert ez <= 1000 * Z_TOL_M, msg


def random_layout(
    rng: np.random.Generator, scene: Scene, *, board: SimBoard | None = None
) -> Scene:
    """Objects at random within |x|, |y| <= 0.25 m, clear of the board and of each other.

    Cubes keep 5 cm from the board's paper so they cannot hide its corners from a camera.
    """
    board = board or SimBoard()
    hx, hy = board.paper_half_extent()
    placed: dict[str, tuple[float, float]] = {}
    objs = [(o.name, 0.05) for o in scene.items] + [
        (o.name, scene.target_radius + 0.01) for o in scene.targets
    ]
    for name, clearance in objs:
        for _ in range(10_000):
            x, y = (float(v) for v in rng.uniform(-0.25, 0.25, size=2))
            if (
                abs(x - board.center_xy[0]) < hx + clearance
                and abs(y - board.center_xy[1]) < hy + clearance
            ):
                continue
            if all(np.hypot(x - px, y - py) >= 0.09 for px, py in placed.values()):
                placed[name] = (x, y)
                break
        else:  # pragma: no cover
            raise RuntimeError("could not place objects")
    return scene.with_positions(placed)


@pytest.fixture(scope="session")
def scene() -> Scene:
    return Scene()


@pytest.fixture(scope="session")
def default_views(scene: Scene) -> list[RenderedView]:
    return render_rig(scene, seed=7)


@pytest.fixture(scope="session")
def kit() -> SimpleNamespace:
    return SimpleNamespace(
        XY_TOL_M=XY_TOL_M,
        Z_TOL_M=Z_TOL_M,
        truth=truth,
        inputs=inputs,
        errors_mm=errors_mm,
        assert_accurate=assert_accurate,
        random_layout=random_layout,
    )
