"""The ``sgm`` command: serve the console, run headless trials and studies, locate items.

Each subcommand lives next to what it drives and registers itself here; bad input gets one line
on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys
from collections.abc import Sequence
from typing import Any

from app.control.guidance import GuidanceError
from app.control.paradigms import SLUGS, ParadigmError, blended, guidance_modes, preset
from app.core.cliargs import CliError, Parser, add_param_argument, output_file, positive
from app.operators.cli import operator_arg

# modules that add their own subcommands with ``add_parser(subparsers)``
_PLUGINS = (
    "app.api.cli",
    "app.operators.cli",
    "app.experiments.fit_cli",  # sgm operator fit: it runs trials, so it lives in app.experiments
    "app.vision.cli",
    "app.experiments.cli",
    "app.devices.cli",
    "app.accel",
    "app.bridge",
    "app.pilot",
)


def _floats(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers like 0,0,1, got {text!r}") from None
    return values


def _add_simulate(sub: argparse._SubParsersAction[Any]) -> None:
    p = sub.add_parser("simulate", help="run one headless two-item trial with a simulated operator")
    p.add_argument("--paradigm", default=None, help=f"one of: {', '.join(SLUGS)}")
    p.add_argument("--alpha", type=_floats, help="blended: per-axis autonomy X,Y,Z in [0, 1]")
    p.add_argument(
        "--guidance",
        default=None,
        help=f"with --alpha only: a guidance law, {', '.join(guidance_modes())} (none)",
    )
    p.add_argument(
        "--operator",
        default="expert",
        type=operator_arg,
        metavar="expert|naive|FILE.json",
        help="a built-in profile or a profile file (sgm operator show --json writes one)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=positive, default=100.0, help="control rate, Hz")
    p.add_argument("--max-time", type=positive, default=300.0, help="give up after S seconds")
    p.add_argument("--scene", help="scene file (JSON); default: the paper's layout")
    p.add_argument(
        "--samples",
        metavar="CSV",
        type=output_file,
        help="write the recorded samples to this CSV file (its folder must exist)",
    )
    p.add_argument(
        "--delay-ms", metavar="D", help="network delay each way, ms (the operator sees old states)"
    )
    p.add_argument("--jitter-ms", metavar="J", help="with the delay: up to J ms more, each way")
    p.add_argument("--loss", metavar="P", help="with the delay: each message lost with P in [0, 1)")
    add_param_argument(p)
    p.add_argument("--list-params", action="store_true", help="list every parameter and exit")
    p.add_argument(
        "--from-study",
        metavar="DIR",
        help="rerun one run of the study written in DIR (with --run), as the study ran it",
    )
    p.add_argument("--run", type=int, metavar="N", help="with --from-study: the run's index")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_simulate)


# what --from-study takes from the study instead (each option's name and its default)
_TRIAL_OPTIONS: dict[str, object] = {
    "paradigm": None, "alpha": None, "guidance": None, "seed": 0, "rate": 100.0,
    "max_time": 300.0, "scene": None, "delay_ms": None, "jitter_ms": None, "loss": None,
    "param": [], "list_params": False,
}  # fmt: skip


def _from_study(args: argparse.Namespace) -> Any:
    """The trial of a study's run (``--from-study DIR --run N``), as the study ran it."""
    from pathlib import Path

    from app.experiments import engine

    if args.run is None:
        raise CliError("--from-study needs --run N (the run's index, 0 for the first)")
    given = [n for n, default in _TRIAL_OPTIONS.items() if getattr(args, n) != default]
    if args.operator != operator_arg("expert"):
        given.append("operator")
    if given:
        names = ", ".join(f"--{n.replace('_', '-')}" for n in given)
        raise CliError(f"--from-study reruns the run as the study ran it: drop {names}")
    try:
        run = engine.study_run(Path(args.from_study), args.run)
    except engine.StudyFolderError as exc:
        raise CliError(str(exc)) from None
    return engine.trial(run)


def _simulate(args: argparse.Namespace) -> int:
    if args.from_study is not None:
        result = _from_study(args)
        _report(args, result, n_items=len(result.samples[0].items), network=None)
        return 0
    if args.run is not None:
        raise CliError("--run goes with --from-study DIR")
    return _simulate_options(args)


def _simulate_options(args: argparse.Namespace) -> int:
    from app.control.tick import ControlConfig
    from app.core.scene import load_scene
    from app.episode.params import apply, operator_paths, parameter_paths, split_operator
    from app.episode.trial import run_trial
    from app.sim.network import from_options
    from app.sim.world import SimParams

    if args.list_params:
        others = [
            name
            for name in ("paradigm", "alpha", "guidance", "samples", "scene", "json")
            if getattr(args, name) not in (None, False)
        ] + (["param"] if args.param else [])
        if others:  # they would be ignored
            raise CliError(f"--list-params lists and exits: drop --{', --'.join(others)}")
        for path, default in {**parameter_paths(), **operator_paths(args.operator)}.items():
            print(f"{path:<40} {default}")
        return 0
    try:
        if args.guidance is not None and args.alpha is None:
            raise CliError(
                "--guidance goes with --alpha (a preset --paradigm has its own guidance: "
                "e.g. --paradigm fixed-assistance, or --alpha 0,0,0 --guidance fixed)"
            )
        if args.alpha is not None:
            if args.paradigm is not None:
                raise CliError("give either --paradigm or --alpha, not both")
            paradigm = blended(args.alpha, args.guidance or "none")
        else:
            paradigm = preset(args.paradigm or "full-teleoperation")
        scene = load_scene(args.scene) if args.scene else None
        base = ControlConfig(scene=scene) if scene is not None else ControlConfig()
        overrides, operator = split_operator(dict(args.param), args.operator)
        config, sim, run = apply(base, SimParams(), overrides)
        rate = float(run["rate_hz"]) if "rate_hz" in overrides else args.rate
        max_time = float(run["max_time_s"]) if "max_time_s" in overrides else args.max_time
        if not (math.isfinite(rate) and rate > 0 and math.isfinite(max_time) and max_time > 0):
            raise CliError("rate_hz and max_time_s must be positive numbers")
        network = from_options(delay_ms=args.delay_ms, jitter_ms=args.jitter_ms, loss=args.loss)
    except (ParadigmError, ValueError, OSError) as exc:
        raise CliError(str(exc).splitlines()[0]) from None
    result = run_trial(
        paradigm,
        operator=operator,
        seed=args.seed,
        rate_hz=rate,
        max_time_s=max_time,
        config=config,
        sim=sim,
        network=network,
    )
    _report(args, result, n_items=len(config.scene.items), network=network)
    return 0


def _report(args: argparse.Namespace, result: Any, *, n_items: int, network: Any) -> None:
    """Write the samples (``--samples``) and print the trial's metrics."""
    from app.episode.samples import to_csv

    if args.samples:
        try:
            with open(args.samples, "w") as fh:
                fh.write(to_csv(result.samples, n_items))
        except OSError as exc:  # checked before the trial; the folder may have gone since
            raise CliError(f"cannot write {args.samples}: {exc.strerror or exc}") from None
    summary = result.summary()
    if args.json:
        print(json.dumps(summary))
    else:
        m = result.metrics
        paradigm = result.paradigm
        err = ", ".join("-" if e is None else f"{e:.1f}" for e in m.placement_error_mm)
        print(f"{paradigm.name} ({result.operator}, seed {result.seed}): ", end="")
        print("completed" if m.completed else "NOT completed", end="")
        print(f" in {m.execution_time_s:.1f} s; placement error {err} mm;", end="")
        print(f" path {m.trajectory_length_m:.2f} m; assistance {m.assistance_mean_n:.2f} N")
        if network is not None and network.active:
            print(
                f"network: {network.command_delay_ms:g} ms up, {network.state_delay_ms:g} ms "
                f"down, jitter {network.jitter_ms:g} ms, loss {network.loss:g}"
            )


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="sgm", description="Soft-growing robot shared-control teleoperation console."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_simulate(sub)
    for name in _PLUGINS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:  # the guidance laws of installed packages are read here, once (their help lists them)
        parser = build_parser()
    except GuidanceError as exc:
        print(f"sgm: error: {exc}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    try:
        code: int = args.func(args)
        sys.stdout.flush()  # inside the try: a closed pipe shows here, not at exit
    except CliError as exc:
        print(f"sgm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"sgm {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader left (``sgm simulate --list-params | head``): nothing more to say to it;
        # stdout goes to /dev/null so that the interpreter's own flush at exit is quiet too
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell reports for a program the pipe ended
    return code


if __name__ == "__main__":
    sys.exit(main())
