"""What every ``sgm`` subcommand shares, wherever it lives: the user-error type (one line on
stderr, exit code 2) and the ``--param PATH=VALUE`` option."""

from __future__ import annotations

import argparse


class CliError(Exception):
    """A user error: printed as one line, exit code 2."""


def param(text: str) -> tuple[str, float | int | bool | str]:
    """``PATH=VALUE`` (e.g. ``aan.k_max=60``): a number, true/false, or text."""
    path, sep, raw = text.partition("=")
    if not sep or not path:
        raise argparse.ArgumentTypeError(f"expected PATH=VALUE like aan.k_max=60, got {text!r}")
    value: float | int | bool | str
    if raw.lower() in ("true", "false"):
        value = raw.lower() == "true"
    else:
        try:
            value = int(raw)
        except ValueError:
            try:
                value = float(raw)
            except ValueError:
                value = raw
    return path.strip(), value


def add_param_argument(p: argparse.ArgumentParser) -> None:
    """``--param PATH=VALUE`` (repeatable): the study files' parameter paths, for one run."""
    p.add_argument(
        "--param",
        type=param,
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="override a control or simulator parameter, e.g. aan.k_max=60 or "
        "sim.tracker.noise_m=0.001 (repeat; sgm simulate --list-params lists them)",
    )
