"""``sgm study tune | compare | delay | run FILE | power``: the paper's studies, any lab's own,
and the power of a planned one.

``tune``, ``compare`` and ``delay`` are the shipped study files (app/data/studies) with a few
options overridden; ``run`` takes any study file. All run through the same engine (cached, a
local process pool or a Dask cluster) and the same analysis, and write the same folder.
``power`` simulates many studies of a design with participants drawn from a population
(app/experiments/power.py) through the same engine and the comparison's analysis.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path
from typing import Any

from app.core.cliargs import at_least
from app.experiments.spec import StudyFileError, StudySpec, builtin, load_study

_workers = at_least(1)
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
        help="output folder (default: $SGM_STUDIES_DIR or var/studies, /NAME-DIGEST: one per "
        "design); a folder holding another design is refused",
    )
    p.add_argument("--fresh", action="store_true", help="ignore (and replace) the run cache")
    p.add_argument(
        "--replace",
        action="store_true",
        help="with --out: put this design's report in a folder that holds another design's "
        "(its report is removed; its cached runs are reused where they match)",
    )
    p.add_argument(
        "--engine",
        choices=("auto", "batch", "pool"),
        default="auto",
        help="batch: trials N at a time; pool: one trial per process at a time, on the random "
        "streams of sgm simulate; auto (default): batch for groups of 64 runs or more",
    )
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    study = sub.add_parser("study", help="run the paper's studies or your own, headless")
    cmds = study.add_subparsers(dest="study_command", required=True, metavar="STUDY")

    tune = cmds.add_parser("tune", help="the paper's 2^6 x reps tuning of assist-as-needed")
    tune.add_argument(  # the ANOVA needs an error term: two repetitions at least
        "--reps", type=at_least(2), default=None, help="repetitions per cell (3; at least 2)"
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
    delay.add_argument(
        "--passivity",
        action="store_true",
        help="with and without the bridge's passivity controller at a simulated device port "
        "(the guidance paradigms, 0/200/400 ms: delay_passivity.toml)",
    )
    _common(delay)
    delay.set_defaults(func=_delay)

    run = cmds.add_parser("run", help="run a study file (TOML; see docs/studies.md)")
    run.add_argument("file", help="the study file")
    _common(run)
    run.set_defaults(func=_run_file)
    _add_power(cmds)


def _counts(text: str) -> tuple[int, ...]:
    """``4,8,12,16``: participant counts, each at least 2."""
    try:
        counts = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated whole numbers like 4,8,12,16, got {text!r}"
        ) from None
    if not counts or min(counts) < 2:
        raise argparse.ArgumentTypeError(
            f"each count must be at least 2 (a paired comparison needs two participants), "
            f"got {text!r}: e.g. --participants 4,8,12,16"
        )
    return counts


def _paradigm_list(text: str) -> tuple[str, ...]:
    from app.control.paradigms import SLUGS

    names = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [n for n in names if n not in SLUGS]
    if not names or bad:
        got = bad[0] if bad else text
        raise argparse.ArgumentTypeError(
            f"unknown paradigm {got!r}: give a comma-separated list of {', '.join(SLUGS)}"
        )
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"each paradigm once, got {text!r}")
    return names


def _spread(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number like 0.2, got {text!r}") from None
    if not (0.0 <= v <= 2.0):
        raise argparse.ArgumentTypeError(
            f"a coefficient of variation between 0 and 2 (0.2: 20 %), got {text}"
        )
    return v


def _add_power(cmds: argparse._SubParsersAction[Any]) -> None:
    from app.core.cliargs import add_param_argument
    from app.lab.schedule import ORDERS

    power = cmds.add_parser(
        "power",
        help="the power of a planned comparison study, from simulated participants",
        description="Simulate many studies of a design (default: the paper's, six paradigms x "
        "5 trials, naive participants) and report how often each of the paper's comparison "
        "claims is detected at each participant count (docs/studies.md, Power before "
        "recruiting).",
    )
    power.add_argument(
        "--participants",
        type=_counts,
        default=None,
        metavar="N,N,...",
        help="participant counts to try, each at least 2 (4,8,12,16)",
    )
    power.add_argument(
        "--paradigms", type=_paradigm_list, default=None, help="comma-separated (all six)"
    )
    power.add_argument(
        "--trials", type=_workers, default=5, help="trials per paradigm (5; at least 1)"
    )
    power.add_argument(
        "--order", choices=ORDERS, default="random", help="block order of each session (random)"
    )
    power.add_argument(
        "--studies", type=_workers, default=100, help="simulated studies per count (100)"
    )
    power.add_argument(
        "--pool",
        type=at_least(2),
        default=None,
        metavar="P",
        help="draw P participants once; every study subsamples them (default: each study "
        "draws its own)",
    )
    power.add_argument(
        "--population",
        nargs="+",
        default=None,
        metavar="FILE.json",
        help="profile files (at least 2) whose spread the participants share",
    )
    power.add_argument(
        "--base",
        default=None,
        metavar="expert|naive|FILE.json",
        help="without --population: the profile the participants vary around (naive)",
    )
    power.add_argument(
        "--spread",
        type=_spread,
        default=None,
        metavar="CV",
        help="without --population: each field's coefficient of variation (0.2)",
    )
    power.add_argument(
        "--unit",
        choices=("trial", "participant"),
        default="participant",
        help="the unit of analysis: participant pairs participants' means, what a sample size "
        "is planned on; trial pairs trials within participants, as sgm study compare does "
        "(optimistic for recruiting) (participant)",
    )
    add_param_argument(power)
    power.add_argument(
        "--dry-run", action="store_true", help="print the plan and its cost estimate, run nothing"
    )
    _common(power)
    power.set_defaults(func=_power)


def _power(args: argparse.Namespace) -> int:
    from app.experiments import power

    design, population = _power_plan(args)
    return _run_power(args, design, population, power.runs(design, population))


def _power_plan(args: argparse.Namespace) -> tuple[Any, Any]:
    from app.core.cliargs import CliError
    from app.experiments import power
    from app.operators.profiles import ProfileError, load_profile

    try:
        if args.population and (args.base is not None or args.spread is not None):
            raise CliError(
                "give either --population FILE.json... (their spread) or --base/--spread, not both"
            )
        if args.population:
            profiles = [load_profile(f) for f in args.population]
            population = power.fitted_population(profiles, files=args.population)
        else:
            base = load_profile(args.base or "naive")
            spread = power.DEFAULT_SPREAD if args.spread is None else args.spread
            population = power.spread_population(base, cv=spread)
        fixed = _fixed_params(dict(args.param))
        design = power.Design(
            paradigms=args.paradigms or power.Design.paradigms,
            trials=args.trials,
            order=args.order,
            counts=args.participants or power.DEFAULT_COUNTS,
            studies=args.studies,
            pool=args.pool,
            seed=0 if args.seed is None else args.seed,
            unit=args.unit,
            fixed=tuple(fixed.items()),
        )
    except (ProfileError, power.PowerError, StudyFileError) as exc:
        raise CliError(str(exc)) from None
    return design, population


def _fixed_params(given: dict[str, Any]) -> dict[str, Any]:
    """``--param`` values checked as a study file's ``fixed`` table is (one line naming the
    path), ints made floats where the parameter is a float: the same cache key either way."""
    from app.episode.params import _check_study_value, study_paths, unknown_path
    from app.experiments.spec import StudyFileError

    valid = study_paths()
    out: dict[str, Any] = {}
    for path, value in given.items():
        if path not in valid:
            raise StudyFileError(f"--param: {unknown_path(path, valid)}")
        try:
            out[path] = _check_study_value(path, value, valid[path])
        except ValueError as exc:
            raise StudyFileError(f"--param: {exc}") from None
    return out


def _run_power(args: argparse.Namespace, design: Any, population: Any, runs: list[Any]) -> int:
    from app import accel
    from app.experiments import engine, folder, power

    runs = engine.with_engine(runs, engine="pool" if args.scheduler else args.engine)
    people = len(design.participants())
    held = _claim(
        args,
        folder.design(
            "power",
            {"design": power.describe_design(design), "population": population.describe},
            [r.key() for r in runs],
            f"{people} participants, counts {','.join(map(str, design.counts))}, "
            f"{design.studies} studies, unit {design.unit}, seed {design.seed}",
        ),
    )
    out, cache = held.path, held.cache
    cached = engine.load_cache(cache)
    todo = {r.key(): r for r in runs if r.key() not in cached}
    compiled = accel.active is not None
    workers = 1 if args.scheduler else args.workers or os.cpu_count() or 1
    cpu = power.estimate_cpu_s(list(todo.values()), compiled=compiled, workers=workers)
    if args.scheduler:
        where = f"Dask at {args.scheduler}"
    else:
        where = (
            f"{workers} process{'es' if workers > 1 else ''}, about {_duration(cpu / workers)} wall"
        )
    core = "compiled core" if compiled else "pure Python; sgm accel build makes it ~2x faster"
    batched = sum(r.engine == "batch" for r in todo.values())
    if batched == len(todo) and todo:
        core = "all N at a time on the batch engine"
    elif batched:
        core += f"; {batched} of them N at a time on the batch engine"
    analysis = power.estimate_analysis_s(design)
    print(
        f"study power: {people} simulated participants x {len(runs) // max(1, people)} trials"
        f" = {len(runs)} trials, {len(runs) - len(todo)} cached; {len(todo)} to run: "
        f"estimated {_duration(cpu)} CPU ({core}) on {where}; then "
        f"{design.studies * len(design.counts)} analyses, about {_duration(analysis)}; "
        f"results in {out}",
        file=sys.stderr,
    )
    print(f"unit of analysis: {power.UNIT_OF_ANALYSIS[design.unit]}", file=sys.stderr)
    if design.unit == "trial":
        print(f"warning: {power.TRIAL_UNIT_WARNING}", file=sys.stderr)
    if args.dry_run:
        return 0
    outcome = _run(args, runs, cache)
    result = power.analyse(
        design, outcome.records, population.describe, progress=not args.no_progress
    )
    result.executed, result.cached = outcome.executed, outcome.cached
    body = result.to_json()
    _phase(args, f"writing power.json and power.png into {out}")
    held.write(
        {
            "power.json": (json.dumps(body, indent=1) + "\n").encode(),
            "power.png": power.figure(result),
        }
    )
    if args.json:
        print(json.dumps(body))
        return 0
    print(f"{outcome.executed} trials executed, {outcome.cached} from the cache")
    print(
        "power (share of studies in which the claim holds) at "
        + ", ".join(f"{n}" for n in design.counts)
        + f" participants, unit of analysis: {power.UNIT_OF_ANALYSIS[design.unit]}:"
    )
    for c in body["claims"]:
        cells = ", ".join("–" if r["power"] is None else f"{r['power']:.2f}" for r in c["power"])
        print(f"  {cells}  {c['claim']}{'' if c['testable'] else ' (not testable here)'}")
    if design.unit == "trial":
        print(f"warning: {power.TRIAL_UNIT_WARNING}")
    print(f"json: {out / 'power.json'}, plot: {out / 'power.png'}")
    return 0


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _with(spec: StudySpec, **changes: Any) -> StudySpec:
    from app.experiments.spec import parse_study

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
    name = "delay_passivity" if args.passivity else "delay"
    return _execute(args, lambda: _with(builtin(name), reps=args.reps, operators=ops))


def _run_file(args: argparse.Namespace) -> int:
    return _execute(args, lambda: load_study(args.file))


def _phase(args: argparse.Namespace, what: str) -> None:
    """One line on stderr as a phase without a bar of its own starts (the analysis and the
    figures take seconds to a minute after the runs' bar has ended)."""
    if not args.no_progress:
        print(f"{what} ...", file=sys.stderr, flush=True)


def _claim(args: argparse.Namespace, design: Any) -> Any:
    """The output folder, made and claimed for ``design`` before the runs (not after them):
    ``--out`` or the design's own folder; the cache emptied with ``--fresh``. A dry run only
    checks it."""
    from app.core.cliargs import CliError, output_dir
    from app.experiments import folder, reports

    if args.replace and not args.out:
        raise CliError("--replace goes with --out (without --out each design has its own folder)")
    out = Path(args.out) if args.out else design.default_folder(reports.default_dir())
    output_dir(out)
    try:
        if getattr(args, "dry_run", False):
            folder.check(out, design, replace=args.replace)
            return folder.StudyFolder(out, design)
        held = folder.claim(out, design, replace=args.replace)
    except folder.FolderHeld as exc:
        raise CliError(str(exc)) from None
    if args.fresh:
        held.cache.unlink(missing_ok=True)
    return held


def _run(args: argparse.Namespace, runs: Any, cache: Path) -> Any:
    """The runs on the engine the options choose (processes or Dask), with its progress bar."""
    from app.core.cliargs import CliError
    from app.experiments import engine

    try:
        return engine.run(
            runs,
            workers=args.workers,
            scheduler=args.scheduler,
            cache=cache,
            progress=not args.no_progress,
            engine=getattr(args, "engine", "pool"),
        )
    except OSError as exc:
        raise CliError(f"cannot run the study: {exc}") from None


def _execute(args: argparse.Namespace, make: Any) -> int:
    from app.core.cliargs import CliError
    from app.experiments import engine, folder, reports

    try:
        spec: StudySpec = make()
        if args.seed is not None:
            spec = _with(spec, seed=args.seed)
    except StudyFileError as exc:
        raise CliError(str(exc)) from None
    runs = engine.with_engine(
        engine.run_specs(spec), engine="pool" if args.scheduler else args.engine
    )
    settings = spec.model_dump(mode="json", exclude={"description"})
    summary = f"{len(runs)} runs, {spec.reps} per cell, seed {spec.seed}"
    held = _claim(args, folder.design(spec.name, settings, [r.key() for r in runs], summary))
    out, cache = held.path, held.cache
    batched = sum(r.engine == "batch" for r in runs)
    where = (
        f"Dask at {args.scheduler}"
        if args.scheduler
        else f"{args.workers or os.cpu_count()} processes"
        + (f", {batched} of them N at a time (batch engine)" if batched else "")
    )
    if not args.json:
        print(f"study {spec.name}: {len(runs)} runs on {where}; results in {out}", file=sys.stderr)
    outcome = _run(args, runs, cache)
    _phase(args, f"analysing {len(outcome.records)} runs ({spec.analysis})")
    result = reports.analyse(spec, outcome.records)
    _phase(args, f"writing the report and its figures into {out}")
    try:
        reports.write(result, held)
    except folder.FolderHeld as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps(result.to_json()))
        return 0
    print(f"{outcome.executed} runs executed, {outcome.cached} from the cache")
    from app.experiments.findings import verdict

    for f in result.findings:
        print(f"  [{verdict(f)}] {f['claim']}")
    if result.sweep is not None:
        _print_sweep(result.sweep, unit=spec.factors[0].unit)
    if result.assistance:
        from app.experiments.numbers import num

        drew = "; ".join(
            f"{d['operator']} {d['paradigm']} mean {num(d['mean_n'])} N (sd {num(d['sd_n'])}, "
            f"median {num(d['q50_n'])}, 95 % {num(d['q95_n'])})"
            for d in result.assistance
        )
        effects = reports.paper_effects()
        print(f"  assistance drawn: {drew}; the paper's tuning effects on H: {effects}")
    if result.recommendation:
        rec = ", ".join(f"{r['label']} {r['level']}" for r in result.recommendation.values())
        print(f"  recommended: {rec}")
    print(f"report: {out / 'report.md'}")
    return 0


def _print_sweep(found: dict[str, Any], *, unit: str) -> None:
    from app.experiments.sweep import least_verdict, verdict

    u = f" {unit}" if unit else ""
    for op, by_metric in found["least_degraded"].items():
        for m, pick in by_metric.items():
            print(f"  least degraded on {m} ({op}): {least_verdict(pick)}")
    cond = found.get("condition")  # a with/without factor: each row is at one of its levels
    for a in found["advantage"]:
        at = f", {cond} = {str(a[cond]).lower()}" if cond else ""
        print(f"  {a['paradigm']} vs {found['baseline']} on {a['metric']}{at}: ", end="")
        print(verdict(a, found["levels"], u))
    print(f"  incomplete runs: {len(found['incomplete'])}")
