"""``sgm hardware fake-mcu`` in its own process, checked by ``sgm hardware check`` over the pty."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.cli import main


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.fixture
def fake_mcu() -> Iterator[tuple[str, str]]:
    """(pty path, mocap address) of a fake MCU running in a child process."""
    mocap = f"127.0.0.1:{_free_udp_port()}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "hardware", "fake-mcu", "--mocap-udp", mocap],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).resolve().parents[2],
    )
    try:
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/"), proc.stderr.read() if proc.stderr else ""
        yield path, mocap
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_check_against_the_fake_mcu_process(
    fake_mcu: tuple[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    path, mocap = fake_mcu
    # staleness limits far above any stall of a busy test machine: this checks the check's
    # steps, not the machine's timing (the defaults, 50 and 100 ms, are for a real robot)
    limits = ["--tip-stale-ms", "5000", "--telemetry-stale-ms", "5000"]
    args = ["hardware", "check", "--serial", path, "--mocap-udp", mocap, "--seconds", "0.5"]
    code = main([*args, "--json", *limits])
    out = json.loads(capsys.readouterr().out)
    assert code == (0 if out["unhealthy_steps"] == 0 else 1), out  # 1: a stall on a busy host
    assert out["fault"] is None and out["bad_lines"] == 0
    assert out["telemetry_hz"] > 0 and out["mocap_hz"] > 0
    assert 0.3 < out["tip"][2] < 0.7  # the start pose, in the base frame (z down)
    assert out["pressure_pa"] > 0
    hold = out["hold"]  # held still: the length in closed loop, not creeping on
    assert hold["ok"] and hold["length_moved_m"] <= 0.003, hold
    estop = out["estop"]  # raised, motion ignored, released
    assert estop["ok"] and estop["acknowledged"] and estop["released"], estop


def test_check_without_a_port_is_a_one_line_user_error(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["hardware", "check", "--serial", "/dev/nonexistent", "--mocap-udp", ":0"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("sgm hardware: error: cannot open the serial port /dev/nonexistent")
    assert len(err.strip().splitlines()) == 1


def test_fake_mcu_rejects_a_bad_transform_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "t.json"
    f.write_text("[[1, 0], [0, 1]]")
    code = main(["hardware", "fake-mcu", "--base-T-mocap", str(f), "--seconds", "0"])
    assert code == 2
    assert "must be 4x4" in capsys.readouterr().err


def test_fake_mcu_refuses_mocap_options_it_would_ignore(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code = main(["hardware", "fake-mcu", "--no-mocap", "--mocap-udp", "127.0.0.1:1"])
    assert code == 2
    assert "--no-mocap sends no tip datagrams: drop --mocap-udp" in capsys.readouterr().err


def test_serve_refuses_hardware_options_for_the_simulator(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code = main(["serve", "--robot", "sim", "--baud", "9600", "--port", "0"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == "sgm serve: error: --baud: only with --robot hardware (ignored otherwise)"


@pytest.mark.parametrize(
    "args",
    [
        ["fake-mcu", "--telemetry-hz", "0"],
        ["fake-mcu", "--mocap-noise", "-1"],
        ["check", "--serial", "loop://", "--seconds", "nan"],
    ],
)
def test_bad_numbers_are_one_line_usage_errors(
    args: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["hardware", *args])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error: argument" in err[0], err
