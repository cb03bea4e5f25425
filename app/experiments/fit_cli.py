"""``sgm operator fit (--trial ID... | --session ID | --samples FILE.csv...)``: an operator
profile fitted to recorded trials (:mod:`app.experiments.fit`).

It is an action of ``sgm operator`` but lives here, in app.experiments, because it simulates whole
trials and reads the study database, both above app.operators in the layers; it adds itself
to ``sgm operator`` through :func:`app.operators.cli.actions`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from app.core.cliargs import CliError, at_least, output_file
from app.operators.cli import actions, operator_arg


def _fields(text: str) -> tuple[str, ...]:
    from app.experiments.fit import FITTED, TRIED  # numpy and the simulator: not for --help

    names = tuple(f.strip() for f in text.split(",") if f.strip())
    bad = [f for f in names if f not in (*FITTED, *TRIED)]
    if not names or bad or len(set(names)) != len(names):
        what = f"unknown field {bad[0]!r}" if bad else "each field once"
        raise argparse.ArgumentTypeError(
            f"{what}; give some of {', '.join((*FITTED, *TRIED))}, e.g. "
            "reaction_s,hesitation_s,search_s,grasp_check_s"
        )
    return names


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    p = actions(sub).add_parser(
        "fit", help="fit a profile to recorded trials (from the database or samples CSVs)"
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--trial", type=at_least(1), nargs="+", metavar="ID", help="trial ids")
    src.add_argument("--session", type=at_least(1), metavar="ID", help="a session's trials")
    src.add_argument("--samples", nargs="+", metavar="FILE.csv", help="exported samples CSVs")
    p.add_argument(
        "--base",
        default="naive",
        type=operator_arg,
        metavar="naive|expert|FILE",
        help="start and the values of the fields held (naive)",
    )
    p.add_argument("--scene", help="with --samples: the scene file they ran (the paper's)")
    p.add_argument(
        "--bridged",
        action="store_true",
        help="with --samples: recorded through sgm bridge (the twins hold its device); the "
        "database's trials say so themselves",
    )
    p.add_argument(
        "--fields",
        type=_fields,
        default=(),
        metavar="LIST",
        help="comma-separated fields to fit, the others held at the base (default: every "
        "field the statistics estimate, docs/operators.md)",
    )
    p.add_argument("--name", default="fitted", help="the fitted profile's name (fitted)")
    p.add_argument(
        "--reps",
        type=at_least(1),
        default=None,
        help="simulated twins per trial (2, and at least 20 in all: 7 each for 3 trials)",
    )
    p.add_argument(
        "--iterations", type=at_least(0), default=6, help="Levenberg-Marquardt steps (6)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated twins (0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", type=output_file, metavar="FILE", help="write the profile (JSON)")
    p.set_defaults(func=_fit)


def _fit(args: argparse.Namespace) -> int:
    from app.config import Settings
    from app.core.scene import Scene, load_scene
    from app.episode.port import PortSpec
    from app.experiments.fit import FitError, fit, read_database, read_samples_csv
    from app.operators.profiles import ProfileError, check_profile, profile_dict

    try:
        check_profile({**profile_dict(args.base), "name": args.name}, source="--name")
    except ProfileError as exc:
        raise CliError(str(exc).removeprefix("--name: field 'name': ")) from None
    try:
        if args.samples:
            try:
                scene = load_scene(args.scene) if args.scene else Scene()
            except (OSError, ValueError) as exc:
                raise CliError(f"--scene {args.scene}: {exc}") from None
            port = PortSpec() if args.bridged else None
            recs = [read_samples_csv(Path(f), scene=scene, port=port) for f in args.samples]
        else:
            url = Settings().database_url
            recs = read_database(url, trials=args.trial or (), session=args.session)
        quiet = args.json or not sys.stderr.isatty()
        result = fit(
            recs,
            base=args.base,
            name=args.name,
            reps=args.reps,
            iterations=args.iterations,
            seed=args.seed,
            fields=args.fields,
            progress=None if quiet else lambda m: print(m, file=sys.stderr),
        )
    except FitError as exc:
        raise CliError(str(exc)) from None
    if args.out:
        Path(args.out).write_text(json.dumps(profile_dict(result.profile), indent=2) + "\n")
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
        return 0
    print(
        f"operator profile {result.profile.name}: fitted to {len(result.trials)} trial(s), "
        f"base {result.base.name}, {result.simulations} simulated trials, "
        f"standardized distance {result.distance:.2f} over {len(result.observed)} statistics"
    )
    print(f"{'field':<15} {'value':>10} {'se':>9}  {'95 % interval':<21} base")
    for k, e in result.estimates.items():
        ci = f"{e.low:.4g} .. {e.high:.4g}"
        print(f"{k:<15} {e.value:>10.4g} {e.se:>9.2g}  {ci:<21} {getattr(result.base, k):g}")
    if result.distance > 4.0 * max(len(result.observed), 1):
        print(
            "the simulated twins do not reproduce these trials (distance well above the number "
            "of statistics): the held fields may be far from this person's; try another --base"
        )
    for a, b, r in result.confounded:
        print(
            f"{a} and {b} are not told apart by these trials (their estimates correlate "
            f"{r:+.2f}): only a combination of the two is known"
        )
    short = result.shortfall()
    if short:
        print(short)
    print("held at the base's value (the data do not identify them):")
    for k, why in result.held.items():
        print(f"  {k} = {getattr(result.profile, k):g}: {why}")
    if args.out:
        print(f"wrote {args.out} (--operator {args.out} reads it)")
    return 0
