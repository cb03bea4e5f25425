"""The sgm command: simulate, its JSON, its samples CSV, and one-line errors."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.core.scene import Scene
from app.episode.metrics import compute
from app.episode.samples import from_csv


def sgm(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_simulate_json_and_samples(tmp_path: Path) -> None:
    csv_path = tmp_path / "s.csv"
    r = sgm("simulate", "--paradigm", "asme", "--seed", "2", "--json", "--samples", str(csv_path))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in (
        "paradigm",
        "operator",
        "seed",
        "completed",
        "execution_time_s",
        "placement_error_mm",
        "placement_error_mean_mm",
        "trajectory_length_m",
        "assistance_mean_n",
        "precision_m",
        "phase_times_s",
    ):
        assert key in out
    assert out["paradigm"] == "asme" and out["completed"] is True
    again = sgm("simulate", "--paradigm", "asme", "--seed", "2", "--json")
    assert again.stdout == r.stdout  # same seed, same output, to the last digit
    # the metrics module gives the same numbers from the CSV, to its 9 significant digits
    # (positions to 0.1 nm: errors agree to a nanometre)
    m = compute(from_csv(csv_path.read_text()), Scene(), completed=True).to_dict()
    assert m["execution_time_s"] == pytest.approx(out["execution_time_s"], rel=1e-9)
    assert m["placement_error_mm"] == pytest.approx(out["placement_error_mm"], abs=1e-6)
    assert m["trajectory_length_m"] == pytest.approx(out["trajectory_length_m"], rel=1e-8)


def test_blended_run() -> None:
    r = sgm("simulate", "--alpha", "0.5,0.5,1", "--guidance", "fixed", "--json", "--max-time", "5")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["paradigm"] == "alpha=0.5,0.5,1+fixed" and out["guidance"] == "fixed"
    assert out["completed"] is False  # 5 s is not enough


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--paradigm", "teleport"], "unknown paradigm"),
        (["--alpha", "0,1.5,0"], "[0, 1]"),
        (["--alpha", "0,x,0"], "expected numbers"),
        (["--rate", "-5"], "positive"),
        (["--rate", "nan"], "positive"),
        (["--paradigm", "asme", "--alpha", "0,0,1"], "not both"),
        (["--param", "aan.kmax=3"], "unknown parameter path 'aan.kmax'"),
        (["--param", "aan.k_max"], "PATH=VALUE"),
        (["--param", "aan.k_max=abc"], "aan.k_max: expected float, got 'abc'"),
        (["--param", "rate_hz=fast"], "rate_hz: expected float"),
        # refused before the trial runs, not after it
        (["--samples", "/missing/dir/x.csv"], "no folder /missing/dir"),
        (["--guidance", "fixed"], "--guidance goes with --alpha"),
        (["--paradigm", "asme", "--guidance", "fixed"], "--guidance goes with --alpha"),
        (["--list-params", "--json"], "drop --json"),
        (["--param", "operator.depth_compression=2"], "operator.depth_compression: must be"),
        (["--param", "operator.name=x"], "unknown parameter path 'operator.name'"),
    ],
)
def test_bad_input_gets_one_line_and_nonzero_exit(args: list[str], needle: str) -> None:
    r = sgm("simulate", *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr


def test_parameters_can_be_overridden() -> None:
    base = ("simulate", "--paradigm", "fixed-assistance", "--seed", "1", "--json")
    default = json.loads(sgm(*base).stdout)
    stiffer = json.loads(sgm(*base, "--param", "fixed.k=20", "--param", "rate_hz=50").stdout)
    assert stiffer["rate_hz"] == 50.0
    assert stiffer["assistance_mean_n"] > default["assistance_mean_n"]
    listed = sgm("simulate", "--list-params")
    assert "aan.k_max" in listed.stdout and "sim.tracker.noise_m" in listed.stdout
    naive = sgm("simulate", "--list-params", "--operator", "naive").stdout.splitlines()
    assert "operator.depth_compression               0.26" in naive  # the profile's own value


def test_a_live_server_refuses_an_operator_field() -> None:
    """``sgm serve --param`` reaches the control and the simulator; its operator is a person."""
    from app.control.tick import ControlConfig
    from app.episode.params import ParameterError, apply
    from app.sim.world import SimParams

    with pytest.raises(ParameterError, match="here the operator is a person"):
        apply(ControlConfig(), SimParams(), {"operator.depth_compression": 0.3})


def test_list_params_into_a_pipe_nobody_reads() -> None:
    """``sgm simulate --list-params | head``: the reader has left (here before the first
    write, so the broken pipe is certain): exit 141 as a shell tool would, no traceback."""
    read, write = os.pipe()
    os.close(read)
    try:
        r = subprocess.run(
            [sys.executable, "-m", "app.cli", "simulate", "--list-params"],
            stdout=write,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
        )
    finally:
        os.close(write)
    assert r.returncode == 141 and r.stderr == "", r.stderr


def test_study_output_folder_is_checked_before_the_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from app.cli import main

    blocker = tmp_path / "file"
    blocker.write_text("")
    code = main(["study", "tune", "--out", str(blocker / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("sgm study: error: cannot create the output folder")
    assert len(err.strip().splitlines()) == 1


def _parsers(parser: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _parsers(sub)


def test_no_sgm_parser_takes_abbreviations() -> None:
    from app.cli import build_parser

    parsers = list(_parsers(build_parser()))
    assert len(parsers) > 20  # every command and action, nested ones included
    assert all(not p.allow_abbrev for p in parsers), [p.prog for p in parsers if p.allow_abbrev]


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["study", "tune", "--rep", "2"], "unrecognized arguments: --rep 2 (did you mean --reps?)"),
        (["study", "compare", "--trails", "3"], "--trails 3 (did you mean --trials?)"),
        (["simulate", "--sed=3", "--jsn"], "(did you mean --seed for --sed, --json for --jsn?)"),
        (["study", "power", "--units", "trial"], "(did you mean --unit?)"),
        (["simulate", "--zzz"], "unrecognized arguments: --zzz (see --help)"),
    ],
)
def test_an_unknown_or_abbreviated_option_gets_a_did_you_mean(
    args: list[str], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from app.cli import main

    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert says in err and "\n" not in err
