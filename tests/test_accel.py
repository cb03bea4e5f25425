"""The compiled core (mypyc) is used only when fresh, and gives the pure code's numbers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest


def sgm(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, **env},
    )


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("accel") / "build"
    r = sgm("accel", "build", env={"SGM_ACCEL_DIR": str(d)})
    assert r.returncode == 0, r.stderr
    return d


def test_compiled_and_pure_give_the_same_numbers(build: Path) -> None:
    compiled = {"SGM_ACCEL_DIR": str(build)}
    status = sgm("accel", "status", env=compiled)
    assert "in use" in status.stdout, status.stdout
    for paradigm, operator in (
        ("assist-as-needed", "naive"),
        ("fixed-assistance", "expert"),
        ("mostly-autonomous", "naive"),
    ):
        args = ("simulate", "--paradigm", paradigm, "--operator", operator, "--seed", "3", "--json")
        fast = sgm(*args, env=compiled)
        pure = sgm(*args, env={"SGM_ACCEL": "0"})
        assert fast.returncode == pure.returncode == 0, fast.stderr + pure.stderr
        assert json.loads(fast.stdout) == json.loads(pure.stdout)
        assert fast.stdout == pure.stdout  # to the last digit


def test_a_stale_build_is_never_used(build: Path, tmp_path: Path) -> None:
    stale = tmp_path / "stale"
    subprocess.run(["cp", "-r", str(build), str(stale)], check=True)
    manifest = json.loads((stale / "manifest.json").read_text())
    manifest["digest"] = "0" * 64  # as if a source changed after the build
    (stale / "manifest.json").write_text(json.dumps(manifest))
    r = sgm("accel", "status", env={"SGM_ACCEL_DIR": str(stale)})
    assert "pure Python core" in r.stdout, r.stdout
    off = sgm("accel", "status", env={"SGM_ACCEL_DIR": str(build), "SGM_ACCEL": "0"})
    assert "turned off" in off.stdout
