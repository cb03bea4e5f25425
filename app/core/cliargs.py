"""What every ``sgm`` subcommand shares, wherever it lives: the parser (one-line usage errors,
no abbreviations), the user-error type (one line on stderr, exit code 2) and the
``--param PATH=VALUE`` option."""

from __future__ import annotations

import argparse
import difflib
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

_HINTS = "_sgm_did_you_mean"  # namespace attribute: unknown option -> the closest known one


class Parser(argparse.ArgumentParser):
    """The ``sgm`` parser: usage errors on one line (``--help`` still shows the full usage),
    and no abbreviated options, so ``--rep 2`` is refused with a "did you mean --reps?" rather
    than taken as ``--reps``, and an option added later cannot change what an old command line
    means. Subparsers are made of the parser's own class, so every ``sgm`` command is one."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        """As argparse's, noting for each unknown option the closest option of this parser (a
        subcommand's parser sees its own options; the top one reports them)."""
        ns, extras = super().parse_known_args(args, namespace)
        hints: dict[str, str] = getattr(ns, _HINTS, {})
        known = [o for o in self._option_string_actions if o.startswith("--")]
        for token in extras:
            name = token.split("=", 1)[0]
            if name.startswith("-") and name not in hints:
                close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
                if close:
                    hints[name] = close[0]
        if hints:
            setattr(ns, _HINTS, hints)
        return ns, extras

    def parse_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> argparse.Namespace:
        ns, extras = self.parse_known_args(args, namespace)
        hints: dict[str, str] = vars(ns).pop(_HINTS, {})
        if extras:
            said = [(k, v) for k, v in hints.items() if k in {e.split("=")[0] for e in extras}]
            hint = ""
            if len(said) == 1:
                hint = f" (did you mean {said[0][1]}?)"
            elif said:
                hint = " (did you mean " + ", ".join(f"{v} for {k}" for k, v in said) + "?)"
            self.error(f"unrecognized arguments: {' '.join(extras)}{hint}")
        return ns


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
        "sim.tracker.noise_m=0.001, or a simulated operator's field, e.g. "
        "operator.depth_compression=0.3 (repeat; sgm simulate --list-params lists them)",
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
