"""The benchmarks still run end to end (figures are printed by ``make bench``, never asserted)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_console_load_bench_runs_and_reports_every_figure() -> None:
    """A 3 s load against a real server, with the observers' process and one probe per CPU."""
    out = subprocess.run(
        [sys.executable, "-m", "bench", "--only", "console", "--quick"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,  # a guard against a hang, never a bound on time
        check=True,
    ).stdout
    acked = re.search(r"(\d+) of (\d+) acked", out)
    assert acked and int(acked[2]) >= 200 and acked[1] == acked[2], out  # every command acked
    for figure in ("tick lateness", "missed deadlines during the load", "machine reference, CPU"):
        assert figure in out, out
    assert "nan" not in out.split("missed deadlines during the load")[1].split("\n")[0], out


def test_the_machine_reference_prints_one_positive_time() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "bench.machine"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    found = re.fullmatch(r"machine reference: (\d+\.\d{3}) s CPU .*\n", out)
    assert found and float(found[1]) > 0.0, out
