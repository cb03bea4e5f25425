"""``sgm study tune | compare | delay | run FILE``: the paper's studies, and any lab's own.

``tune``, ``compare`` and ``delay`` are the shipped study files (app/data/studies) with a few
options overridden; ``run`` takes any study file. All run through the same engine (cached, a
local process pool or a Dask cluster) and the same analysis, and write the same folder.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path
from typing import Any

from app.study.spec import StudyError, StudySpec, builtin, load_study


def _at_least(low: int) -> Any:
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


_workers = _at_least(1)
_OPERATORS = "comma-separated built-in names or profile files, FILE.json (expert,naive)"
_ADDRESS = re.compile(r"^(?:[a-z]+://)?(?:\[[0-9A-Fa-f:.]+\]|[^\s/:\[\]]+):(\d{1,5})$")


def _scheduler(text: str) -> str:
    """A Dask scheduler address, ``tcp://HOST:PORT`` (checked here: dask's own error on a
    malformed one is a traceback)."""
    m = _ADDRESS.match(text)
    if not m or not 1 <= int(m.group(1)) <= 65535:
        raise argparse.ArgumentTypeError(f"expected tcp://HOST:PORT, got {text!r}")
    return text


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--seed", type=int, default=None, help="study seed, any integer (default: the file's)"
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=_workers, default=None, help="local processes, at least 1 (CPU count)"
    )
    where.add_argument(
        "--scheduler", type=_scheduler, metavar="tcp://HOST:PORT", help="run on a Dask cluster"
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (default: $SGM_STUDIES_DIR or var/studies, /NAME)",
    )
    p.add_argument("--fresh", action="store_true", help="ignore (and replace) the run cache")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    study = sub.add_parser("study", help="run the paper's studies or your own, headless")
    cmds = study.add_subparsers(dest="study_command", required=True, metavar="STUDY")

    tune = cmds.add_parser("tune", help="the paper's 2^6 x reps tuning of assist-as-needed")
    tune.add_argument(  # the ANOVA needs an error term: two repetitions at least
        "--reps", type=_at_least(2), default=None, help="repetitions per cell (3; at least 2)"
    )
    tune.add_argument("--operator", default=None, metavar="expert|naive|FILE.json", help="(naive)")
    _common(tune)
    tune.set_defaults(func=_tune)

    compare = cmds.add_parser("compare", help="the paper's six-paradigm comparison")
    compare.add_argument(
        "--trials", type=_workers, default=None, help="trials per cell (5; at least 1)"
    )
    compare.add_argument("--operators", default=None, help=_OPERATORS)
    _common(compare)
    compare.set_defaults(func=_compare)

    delay = cmds.add_parser("delay", help="the six paradigms against the network delay")
    delay.add_argument(
        "--reps", type=_workers, default=None, help="seeds per cell (10; at least 1)"
    )
    delay.add_argument("--operators", default=None, help=_OPERATORS)
    _common(delay)
    delay.set_defaults(func=_delay)

    run = cmds.add_parser("run", help="run a study file (TOML; see docs/studies.md)")
    run.add_argument("file", help="the study file")
    _common(run)
    run.set_defaults(func=_run_file)


def _with(spec: StudySpec, **changes: Any) -> StudySpec:
    from app.study.spec import parse_study

    data = spec.model_dump()
    data.update({k: v for k, v in changes.items() if v is not None})
    return parse_study(data, source="options")


def _tune(args: argparse.Namespace) -> int:
    ops = [args.operator] if args.operator else None
    return _execute(args, lambda: _with(builtin("tune"), reps=args.reps, operators=ops))


def _compare(args: argparse.Namespace) -> int:
    ops = [o.strip() for o in args.operators.split(",") if o.strip()] if args.operators else None
    return _execute(args, lambda: _with(builtin("compare"), reps=args.trials, operators=ops))


def _delay(args: argparse.Namespace) -> int:
    ops = [o.strip() for o in args.operators.split(",") if o.strip()] if args.operators else None
    return _execute(args, lambda: _with(builtin("delay"), reps=args.reps, operators=ops))


def _run_file(args: argparse.Namespace) -> int:
    return _execute(args, lambda: load_study(args.file))


def _execute(args: argparse.Namespace, make: Any) -> int:
    from app.core.cliargs import CliError, output_dir
    from app.study import engine, reports

    try:
        spec: StudySpec = make()
        if args.seed is not None:
            spec = _with(spec, seed=args.seed)
    except StudyError as exc:
        raise CliError(str(exc)) from None
    out = Path(args.out) if args.out else reports.default_dir() / spec.name
    output_dir(out)  # before the runs, not after them
    cache = out / "cache.jsonl"
    if args.fresh:
        cache.unlink(missing_ok=True)
    runs = engine.run_specs(spec)
    where = (
        f"Dask at {args.scheduler}"
        if args.scheduler
        else f"{args.workers or os.cpu_count()} processes"
    )
    if not args.json:
        print(f"study {spec.name}: {len(runs)} runs on {where}; results in {out}", file=sys.stderr)
    try:
        outcome = engine.run(
            runs,
            workers=args.workers,
            scheduler=args.scheduler,
            cache=cache,
            progress=not args.no_progress,
        )
    except OSError as exc:
        raise CliError(f"cannot run the study: {exc}") from None
    result = reports.analyse(spec, outcome.records)
    reports.write(result, out)
    if args.json:
        print(json.dumps(result.to_json()))
        return 0
    print(f"{outcome.executed} runs executed, {outcome.cached} from the cache")
    for f in result.findings:
        print(f"  [{'holds' if f['holds'] else 'does not hold'}] {f['claim']}")
    if result.sweep is not None:
        _print_sweep(result.sweep, unit=spec.factors[0].unit)
    if result.recommendation:
        rec = ", ".join(f"{r['label']} {r['level']}" for r in result.recommendation.values())
        print(f"  recommended: {rec}")
    print(f"report: {out / 'report.md'}")
    return 0


def _print_sweep(found: dict[str, Any], *, unit: str) -> None:
    from app.study.sweep import verdict

    u = f" {unit}" if unit else ""
    for op, by_metric in found["least_degraded"].items():
        for m, p in by_metric.items():
            print(f"  least degraded on {m} ({op}): {p}")
    for a in found["advantage"]:
        print(f"  {a['paradigm']} vs {found['baseline']} on {a['metric']}: ", end="")
        print(verdict(a, found["levels"], u))
    print(f"  incomplete runs: {len(found['incomplete'])}")
