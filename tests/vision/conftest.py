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
from app.vision.synthetic import RenderedView, render_rig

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
