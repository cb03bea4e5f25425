"""Run a study's trials: in this process, on a local process pool, or on a Dask cluster.

Every run is a plain, picklable :class:`RunSpec` and a pure function of it (the simulator and the
simulated operator are seeded from it), so results are identical wherever they run: in this
process, in the pool, on Dask, or N at a time on the batch engine, which draws each run's very
numbers (:mod:`app.core.draws`); :func:`study_run` gives a study folder's run back for
``sgm simulate --from-study``. Finished
runs are appended to a cache (one JSON line per run, keyed by a hash of the run spec, written
with a single ``write`` on an append-only file and flushed), so a study stopped by Ctrl-C or a
crash resumes with only the missing runs; a torn last line is ignored.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import json
import logging
import multiprocessing
import os
import threading
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tqdm import tqdm

from app.control.paradigms import blended
from app.control.tick import ControlConfig
from app.core.vectors import Vec3
from app.episode.metrics import Metrics
from app.episode.params import OPERATOR, apply, split_network, split_operator, split_port
from app.experiments.design import plan
from app.experiments.spec import StudySpec, Value
from app.operators.human import OperatorProfile
from app.operators.profiles import profile_dict
from app.sim.world import SimParams

if TYPE_CHECKING:
    from app.episode.trial import TrialResult

log = logging.getLogger(__name__)

Record = dict[str, Any]
# bump when a change to the simulator or metrics invalidates cached runs (4: one family of random
# streams for every engine, docs/studies.md; 5: the naive operator's depth compression)
CACHE_VERSION = 5


@dataclass(frozen=True, slots=True)
class RunSpec:
    """Everything one run depends on (and nothing else)."""

    index: int
    cell: int
    rep: int
    paradigm: str
    alpha: Vec3
    guidance: str
    operator: str
    seed: int
    params: tuple[tuple[str, Value], ...] = ()  # parameter path -> value (fixed + factors)
    levels: tuple[tuple[str, Value], ...] = ()  # the factor part of ``params``
    profile: OperatorProfile | None = None  # a profile file's values; None: the built-in
    engine: str = "scalar"  # "batch": run N at a time (app/episode/batch.py), the same trial

    def key(self) -> str:
        """Content hash: the same trial gets the same key in any study, at any position."""
        body = [CACHE_VERSION, list(self.alpha), self.guidance, self.operator, self.seed]
        body.append(sorted([p, v] for p, v in self.params))
        if self.profile is not None:  # (a built-in's keys stay what they were)
            body.append(profile_dict(self.profile))
        text = json.dumps(body, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:24]


def run_specs(spec: StudySpec) -> list[RunSpec]:
    """The study's runs as picklable specs, in design order."""
    out: list[RunSpec] = []
    for r in plan(spec):
        params = {**spec.fixed, **dict(r.cell.levels)}
        out.append(
            RunSpec(
                index=r.index,
                cell=r.cell.index,
                rep=r.rep,
                paradigm=r.cell.paradigm.label,
                alpha=r.cell.paradigm.alpha,
                guidance=r.cell.paradigm.guidance,
                operator=r.cell.operator,
                seed=r.seed,
                params=tuple(params.items()),
                levels=r.cell.levels,
                profile=spec.operator_profile(r.cell.operator),
            )
        )
    return out


class StudyFolderError(ValueError):
    """A study folder or run that :func:`study_run` cannot give back (one line, for the CLI)."""


def study_run(folder: Path, index: int) -> RunSpec:
    """Run ``index`` of the study written in ``folder`` (its ``study.json``), as it ran: its
    spec, seed, operator, parameters, network and port."""
    from app.experiments.spec import StudyFileError, parse_study

    path = folder / "study.json"
    try:
        data = json.loads(path.read_text())
        spec = parse_study(data["spec"], source=str(path))
    except FileNotFoundError:
        raise StudyFolderError(f"{folder}: not a study folder (no study.json)") from None
    except (OSError, ValueError, KeyError, TypeError, StudyFileError) as exc:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise StudyFolderError(f"{path}: cannot read the study: {why}") from None
    runs = run_specs(spec)
    if not 0 <= index < len(runs):
        raise StudyFolderError(f"run {index}: study {spec.name} has runs 0 to {len(runs) - 1}")
    return runs[index]


def execute(run: RunSpec) -> Record:
    """Run one trial (top-level so that process pools and Dask can pickle it)."""
    return {"key": run.key(), "run": asdict(run), "summary": trial(run).summary()}


def trial(run: RunSpec) -> TrialResult:
    """The trial of a run, with its samples, as every engine runs it."""
    from app.episode.trial import run_trial
    from app.operators.human import PROFILES

    params, network = split_network(dict(run.params))
    params, port = split_port(params)
    params, profile = split_operator(params, run.profile or PROFILES[run.operator])
    config, sim, fields = apply(ControlConfig(), SimParams(), params)
    return run_trial(
        blended(list(run.alpha), run.guidance),
        operator=profile,
        seed=run.seed,
        rate_hz=float(fields["rate_hz"]),
        max_time_s=float(fields["max_time_s"]),
        config=config,
        sim=sim,
        network=network,
        port=port,
    )


def batchable(run: RunSpec) -> bool:
    """Whether the batch engine can run it: a direct link with the static hand (a simulated
    network or device port runs on the scalar path)."""
    params, network = split_network(dict(run.params))
    _, port = split_port(params)
    return (network is None or not network.active) and port is None


ENGINES = ("auto", "batch", "pool")
AUTO_MIN_GROUP = 64  # runs per batch group from which the batch engine beats the pool


def with_engine(runs: Iterable[RunSpec], *, engine: str = "pool") -> list[RunSpec]:
    """The runs marked for the engine that will run them (the engine is not part of a run's
    key: every engine gives the same trial).

    ``pool``: all on the pool. ``batch``: all that it can run on the batch engine. ``auto``: the
    batch engine for groups (:func:`batch_groups`) of at least :data:`AUTO_MIN_GROUP` runs, where
    its fixed cost per tick is shared widely enough to beat the pool (docs/studies.md); the pool
    for the rest.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine: choose one of {', '.join(ENGINES)}, got {engine!r}")
    runs = list(runs)
    if engine == "pool":
        return runs
    ok = [r for r in runs if batchable(r)]
    chosen = {id(r) for r in ok}
    if engine == "auto":
        chosen = {id(r) for g in batch_groups(ok) if len(g) >= AUTO_MIN_GROUP for r in g}
    return [replace(r, engine="batch") if id(r) in chosen else r for r in runs]


def _setup(run: RunSpec) -> tuple[ControlConfig, SimParams, OperatorProfile, float, float]:
    from app.operators.human import PROFILES

    config, sim, rate, length = _configured(run.params)
    _, profile = split_operator(dict(run.params), run.profile or PROFILES[run.operator])
    return config, sim, profile, rate, length


def _configured(
    params: tuple[tuple[str, Value], ...],
) -> tuple[ControlConfig, SimParams, float, float]:
    """A parameter set applied: the configuration, the simulator's, the rate and the length."""
    chosen, _ = split_network(dict(params))
    chosen, _ = split_port(chosen)
    chosen = {k: v for k, v in chosen.items() if not k.startswith(OPERATOR)}  # (the profile's)
    config, sim, fields = apply(ControlConfig(), SimParams(), chosen)
    return config, sim, float(fields["rate_hz"]), float(fields["max_time_s"])


def batch_groups(runs: Sequence[RunSpec]) -> list[list[RunSpec]]:
    """The runs in groups that can share a batch (same paradigm, structure, rate, length).

    A run's group is worked out once per distinct parameter set and profile: a power study's
    48,000 runs have a few of each, and walking every run's configuration took minutes."""
    from app.operators.human import PROFILES

    groups: dict[tuple[object, ...], list[RunSpec]] = {}
    for r in runs:
        profile = r.profile or PROFILES[r.operator]
        key = (r.alpha, r.guidance, _params_group(r.params), _profile_group(profile))
        groups.setdefault(key, []).append(r)
    return list(groups.values())


@functools.lru_cache(maxsize=4096)
def _params_group(params: tuple[tuple[str, Value], ...]) -> tuple[float, float, str]:
    """What of a parameter set decides a batch: the rate, the length, the structure."""
    from app.episode.batch import batch_key

    config, sim, rate, length = _configured(params)
    return rate, length, batch_key(config=config, sim=sim)


@functools.lru_cache(maxsize=4096)
def _profile_group(profile: OperatorProfile) -> str:
    """What of an operator profile decides a batch (its structure, not its numbers)."""
    from app.episode.batch import batch_key

    return batch_key(profile=profile)


def batch_chunks(runs: Sequence[RunSpec], workers: int) -> list[list[RunSpec]]:
    """The batches the batch engine runs: each group of :func:`batch_groups` split in up to
    ``workers`` parts (of 8 runs or more), one process each."""
    chunks: list[list[RunSpec]] = []
    for group in batch_groups(runs):
        parts = max(1, min(workers, len(group) // 8))
        chunks.extend(group[i::parts] for i in range(parts))
    return chunks


def execute_batch(runs: Sequence[RunSpec], sink: Any = None) -> list[Record]:
    """Run a group of :func:`batch_groups` at once (top-level, for process pools).

    ``sink``: a callable or a queue (``put``) that gets each run's record as soon as the run
    ends; the records are then not returned.
    """
    from app.episode.batch import run_batch, stack
    from app.episode.trial import TrialResult

    setups = [_setup(r) for r in runs]
    first = runs[0]
    paradigm = blended(list(first.alpha), first.guidance)
    rate, length = setups[0][3], setups[0][4]
    out: list[Record] = []

    def record(i: int, m: Metrics) -> None:
        r, profile = runs[i], setups[i][2]
        summary = TrialResult(paradigm, profile.name, r.seed, rate, m, []).summary()
        rec = {"key": r.key(), "run": asdict(r), "summary": summary}
        if sink is None:
            out.append(rec)
        elif callable(sink):
            sink(rec)
        else:
            sink.put(rec)

    run_batch(
        paradigm,
        operator=stack([s[2] for s in setups]),
        seeds=[r.seed for r in runs],
        rate_hz=rate,
        max_time_s=length,
        config=stack([s[0] for s in setups]),
        sim=stack([s[1] for s in setups]),
        on_done=record,
    )
    return out


def _run_batches(todo: Sequence[RunSpec], workers: int, done: Callable[[Record], None]) -> None:
    """The batch engine: each group split in ``workers`` parts, one process each.

    The workers run the pure Python core (``SGM_ACCEL=0``): the compiled one holds floats only.
    """
    from app import accel

    chunks = batch_chunks(todo, workers)
    if accel.active is None and (workers <= 1 or len(chunks) <= 1):  # no process to start
        for chunk in chunks:
            execute_batch(chunk, done)
        return
    before = os.environ.get("SGM_ACCEL")
    os.environ["SGM_ACCEL"] = "0"  # for the spawned workers, which import app afresh
    ctx = multiprocessing.get_context("spawn")
    # each run's record comes back as soon as the run ends, through a pipe the workers inherit
    # (a manager's queue would start a third process, which took a second of CPU from the
    # two workers' start; a SimpleQueue writes at once, so a finished batch has sent all)
    records = ctx.SimpleQueue()
    pool = ProcessPoolExecutor(
        max_workers=max(1, min(workers, len(chunks))),
        mp_context=ctx,
        initializer=_sink_to,
        initargs=(records,),
    )
    try:
        pending: set[Future[list[Record]]] = {pool.submit(_execute_to_sink, c) for c in chunks}
        _restore("SGM_ACCEL", before)
        warming: threading.Thread | None = None
        while pending:
            finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            _drain(records, done)
            for fut in finished:
                fut.result()  # a worker's exception stops the study (what ended is cached)
            if finished and pending and warming is None:  # a core is free from here on
                warming = threading.Thread(target=_warm_analysis, name="warm-analysis")
                warming.start()
        _drain(records, done)
        if warming is not None:
            warming.join()
    finally:
        _restore("SGM_ACCEL", before)
        pool.shutdown(wait=True, cancel_futures=True)
        records.close()


# what a study's analysis imports (experiments.anova, experiments.findings): seconds of imports
ANALYSIS_MODULES = ("scipy.stats", "statsmodels.formula.api", "statsmodels.stats.anova")


def _warm_analysis() -> None:
    """Import the analysis's modules on a core that a finished worker left free, so that the
    analysis after the runs does not wait for them (about 1.5 s on the development VM)."""
    for name in ANALYSIS_MODULES:
        try:
            importlib.import_module(name)
        except Exception:  # the analysis will say so itself, if it needs the module
            log.debug("warm-up import of %s failed", name, exc_info=True)


def _drain(records: Any, done: Callable[[Record], None]) -> None:
    while not records.empty():
        done(records.get())


_SINK: Any = None  # a batch worker's queue to the study (set as the worker starts)


def _sink_to(records: Any) -> None:
    global _SINK
    _SINK = records


def _execute_to_sink(runs: Sequence[RunSpec]) -> list[Record]:
    """:func:`execute_batch` in a batch worker, each record to the study's queue."""
    return execute_batch(runs, _SINK)


def _restore(name: str, value: str | None) -> None:
    if value is None:
        os.environ.pop(name, None)
    else:
        os.environ[name] = value


# --- cache -------------------------------------------------------------------------------------


def load_cache(path: Path) -> dict[str, Record]:
    """Cached records by key; lines that do not parse (a torn last write) are skipped."""
    out: dict[str, Record] = {}
    try:
        text = path.read_text()
    except FileNotFoundError:
        return out
    for line in text.splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and "key" in rec and "summary" in rec:
            out[rec["key"]] = rec
    return out


class _Cache:
    """Append-only JSON lines; each record goes out in one write and is flushed to disk."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._fd: int | None = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            # a torn line from an earlier crash must not swallow the next record
            size = os.fstat(self._fd).st_size
            if size and not path.read_bytes().endswith(b"\n"):
                os.write(self._fd, b"\n")

    def add(self, rec: Record) -> None:
        if self._fd is not None:
            os.write(self._fd, (json.dumps(rec, separators=(",", ":")) + "\n").encode())
            os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


# --- execution ---------------------------------------------------------------------------------


@dataclass
class Outcome:
    """The records in design order, and how many runs this call actually executed."""

    records: list[Record]
    executed: int
    cached: int
    backend: str = field(default="local")


def _pool(workers: int) -> ProcessPoolExecutor:
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["app.experiments.engine", "app.episode.trial"])
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx)


def _run_local(todo: Sequence[RunSpec], workers: int, done: Callable[[Record], None]) -> None:
    if workers <= 1 or len(todo) <= 1:
        for run in todo:
            done(execute(run))
        return
    pool = _pool(min(workers, len(todo)))
    try:
        pending: set[Future[Record]] = {pool.submit(execute, r) for r in todo}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                done(fut.result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _run_dask(todo: Sequence[RunSpec], scheduler: Any, done: Callable[[Record], None]) -> None:
    from dask.distributed import Client, as_completed

    client = Client(scheduler) if isinstance(scheduler, str) else scheduler
    try:
        futures = client.map(execute, list(todo), pure=False)
        try:
            for _fut, rec in as_completed(futures, with_results=True):
                done(rec)
        finally:
            client.cancel(futures)
    finally:
        if isinstance(scheduler, str):
            client.close()


def run(
    runs: Iterable[RunSpec],
    *,
    workers: int | None = None,
    scheduler: Any = None,
    cache: Path | None = None,
    progress: bool = False,
    on_result: Callable[[Record], None] | None = None,
    engine: str = "pool",
) -> Outcome:
    """Execute the runs not already in ``cache``; returns every record in run order.

    ``scheduler`` is a Dask scheduler address (``tcp://host:port``) or a ``dask.distributed``
    Client; without it, ``workers`` processes (default: the CPU count) run the trials.
    ``on_result`` sees each new record after it is cached (an exception there stops the study,
    with everything finished so far kept). ``engine`` (:func:`with_engine`): ``batch`` runs the
    local runs that allow it N at a time (:mod:`app.episode.batch`: the same trials, so the same
    cache keys), ``auto`` does so for the large groups only, ``pool`` for none.
    """
    runs = list(runs)
    runs = with_engine(runs, engine="pool" if scheduler is not None else engine)
    cached = load_cache(cache) if cache is not None else {}
    by_key = {r.key(): cached[r.key()] for r in runs if r.key() in cached}
    unique: dict[str, RunSpec] = {}  # duplicate specs (same content, other index) run once
    for r in runs:
        if r.key() not in by_key:
            unique.setdefault(r.key(), r)
    store = _Cache(cache)
    bar = tqdm(total=len(runs), initial=len(by_key), unit="run", disable=not progress)
    executed = 0

    def done(rec: Record) -> None:
        nonlocal executed
        rec = json.loads(json.dumps(rec))  # the same types whether fresh or from the cache
        store.add(rec)
        by_key[rec["key"]] = rec
        executed += 1
        bar.update(1)
        if on_result is not None:
            on_result(rec)

    backend = "local"
    try:
        if scheduler is not None:
            backend = "dask"
            _run_dask(list(unique.values()), scheduler, done)
        else:
            todo = list(unique.values())
            n = workers or os.cpu_count() or 1
            batched = [r for r in todo if r.engine == "batch"]
            if batched:
                backend = "batch"
                _run_batches(batched, n, done)
            _run_local([r for r in todo if r.engine != "batch"], n, done)
    finally:
        bar.close()
        store.close()
    records = []
    for r in runs:
        rec = dict(by_key[r.key()])
        rec["run"] = json.loads(
            json.dumps(asdict(r))
        )  # position in this study (a cached run may come from another)
        records.append(rec)
    return Outcome(records, executed, len(runs) - executed, backend)
