"""Shared fixtures for the vision tests: the default scene rendered once, and ``kit``, the
helpers (truths, inputs, accuracy checks, random layouts) as a fixture so the test modules
need no import path tricks."""

from __future__ import annotations

from collections.abc import Sequence
from types import SimpleNamespace

import numpy as np
import pytest

from app.core.scene import Scene
from app.vision.scan import CameraInput, ScanResult, inputs_from
from app.vision.sim_accuracy import random_layout, truth
from app.vision.synthetic import Lighting, RenderedView, render_rig

XY_TOL_M = 0.003
Z_TOL_M = 0.005


def inputs(views: Sequence[RenderedView], *, depth: bool = True) -> list[CameraInput]:
    return inputs_from(views, use_depth=depth)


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


@pytest.fixture(scope="session")
def scene() -> Scene:
    return Scene()


@pytest.fixture(scope="session")
def default_views(scene: Scene) -> list[RenderedView]:
    return render_rig(scene, seed=7)


LIGHTINGS = {
    "dark": Lighting(gain=0.5, offset=-5.0, gradient=(0.2, -0.15)),
    "bright": Lighting(
        gain=1.5, offset=8.0, gradient=(-0.2, 0.15), white_balance=(0.95, 1.0, 1.05)
    ),
}


@pytest.fixture(scope="session", params=sorted(LIGHTINGS))
def lit_views(request: pytest.FixtureRequest, scene: Scene) -> tuple[str, list[RenderedView]]:
    """The default scene under dark and under bright light (rendered once per session)."""
    return request.param, render_rig(scene, seed=21, lighting=LIGHTINGS[request.param])


def assert_no_silent_error(result: ScanResult, scene: Scene, *, label: str = "") -> None:
    """No confident position off by more than the target, and every located position's
    reported uncertainty covers its true error."""
    t = truth(scene)
    for name, fused in result.objects.items():
        d = fused.position - t[name]
        exy, ez = float(np.hypot(d[0], d[1])), abs(float(d[2]))
        msg = f"{label} {name}: error {1000 * exy:.2f} mm, {fused}, uncertain {result.uncertain}"
        assert exy <= fused.xy_uncertainty_m and ez <= fused.z_uncertainty_m, msg
        if name not in result.uncertain:
            assert exy <= result.target_xy_m and ez <= result.target_z_m, msg
    for name in result.missing:
        assert result.missing_reasons[name], result.missing_reasons


@pytest.fixture(scope="session")
def kit() -> SimpleNamespace:
    return SimpleNamespace(
        XY_TOL_M=XY_TOL_M,
        Z_TOL_M=Z_TOL_M,
        truth=truth,
        inputs=inputs,
        errors_mm=errors_mm,
        assert_accurate=assert_accurate,
        assert_no_silent_error=assert_no_silent_error,
        random_layout=random_layout,
    )
