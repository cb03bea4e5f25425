"""What every ``sgm`` subcommand shares, wherever it lives: the user-error type (one line on
stderr, exit code 2) and the ``--param PATH=VALUE`` option."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path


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


def output_file(text: str) -> str:
    """An argparse type for a file to write: its folder must exist and be writable, so a typo
    is refused at once rather than after the work that was to fill it."""
    path = Path(text)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not a file")
    if not folder.is_dir():
        raise argparse.ArgumentTypeError(f"cannot write {text}: no folder {folder}")
    if not os.access(folder, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise argparse.ArgumentTypeError(f"cannot write {text}: permission denied")
    return text


def output_dir(path: Path) -> None:
    """Create an output folder (and its parents) before the work starts; CliError if it
    cannot be created or written."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"cannot create the output folder {path}: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK):
        raise CliError(f"cannot write into the output folder {path}: permission denied")


def at_least(low: int) -> Callable[[str], int]:
    """An argparse type: a whole number >= ``low`` (the one-line error says the minimum)."""

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if n < low:
            raise argparse.ArgumentTypeError(f"must be at least {low}, got {n}")
        return n

    parse.__name__ = f"at_least_{low}"
    return parse


def positive(text: str) -> float:
    """An argparse type: a finite number above zero (a rate, a duration, a scale)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return v


def non_negative(text: str) -> float:
    """An argparse type: a finite number, zero or more (a noise level)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"must be zero or more, got {text}")
    return v
