"""Headless trials N at a time: the same step as :mod:`app.episode.trial`, on (N,) arrays.

Every piece a headless trial runs (the simulated operator, goal selection, the paradigm's
blend, guidance, low-level control, robot, gripper, cubes, tracker, metrics) is written once
for floats and arrays (:mod:`app.core.num`), so a batch advances all its runs per numpy call
instead of one run per Python call. The runs of a batch share the paradigm, the operator model's
structure, the scene and the rate; numeric parameters (assist-as-needed's factors, an operator
profile's fields) may differ per run (:func:`stack`).

Each run draws from its own stream (:class:`app.core.draws.Streams`), a function of its seed
only: a run gives the same numbers in any batch, beside any other runs, and alone, and they
are the numbers the same seed draws on the scalar path (:func:`app.episode.trial.run_trial`),
so a run here is that trial, to the bit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np

from app.control.paradigms import Paradigm
from app.control.tick import ControlConfig, initial
from app.core import num, runs
from app.core.draws import Streams
from app.core.messages import OperatorView
from app.episode.episode import step as episode_step
from app.episode.metrics import Metrics, Tally
from app.episode.trial import OPERATOR_SEED_OFFSET
from app.operators.human import SITE as OPERATOR_SITE
from app.operators.human import OperatorProfile, SimulatedOperator
from app.sim.world import SITE as WORLD_SITE
from app.sim.world import SimParams, SimWorld

T = TypeVar("T")


def stack(values: Sequence[T]) -> T:
    """One configuration for N runs: fields that differ become (N,) arrays.

    Equal fields stay what they are; nested dataclasses are stacked field by field. Only
    numbers may differ (a ``ValueError`` names the field otherwise): the structure of a batch
    (the scene, the device mappings, the windows' lengths) is one for all its runs.
    """
    return _stack(list(values), "config")


_STRUCTURAL = {"slope_window_s", "window_s", "rate_hz"}
_LABELS = {"name"}  # a profile's name labels results only: each run's stays in its record


def _stack(values: list[Any], where: str) -> Any:
    first = values[0]
    if all(v == first for v in values[1:]):
        return first
    if dataclasses.is_dataclass(first) and not isinstance(first, type):
        changes = {
            f.name: _stack([getattr(v, f.name) for v in values], f"{where}.{f.name}")
            for f in dataclasses.fields(first)
        }
        return dataclasses.replace(first, **changes)
    laws = where == "config.laws"  # each guidance law's parameters, by its key
    if laws and all(isinstance(v, dict) and v.keys() == first.keys() for v in values):
        return {k: _stack([v[k] for v in values], f"{where}.{k}") for k in first}
    if isinstance(first, tuple) and all(
        isinstance(v, tuple) and len(v) == len(first) for v in values
    ):
        return tuple(_stack([v[j] for v in values], f"{where}[{j}]") for j in range(len(first)))
    last = where.rsplit(".", 1)[-1]
    if last in _LABELS:
        return first
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    if not numeric or last in _STRUCTURAL:
        raise ValueError(f"{where}: differs between the runs of a batch; run them apart")
    return np.array([float(v) for v in values])


def batch_key(
    *,
    config: ControlConfig | None = None,
    sim: SimParams | None = None,
    profile: OperatorProfile | None = None,
) -> str:
    """Runs with the same key can share a batch: they differ in numbers :func:`stack` allows.
    (The key of the parts given; the engine keys parameters and profiles apart.)"""
    parts: list[str] = []

    def walk(obj: Any, path: str) -> None:
        if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            for f in dataclasses.fields(obj):
                walk(getattr(obj, f.name), f"{path}.{f.name}")
        elif isinstance(obj, dict) and path == "config.laws":  # each law's parameters by key
            for k, v in obj.items():
                walk(v, f"{path}.{k}")
        elif path.rsplit(".", 1)[-1] in _LABELS:
            return
        elif (
            isinstance(obj, bool)
            or not isinstance(obj, int | float)
            or path.rsplit(".", 1)[-1] in _STRUCTURAL
        ):
            parts.append(f"{path}={obj!r}")

    for part, path in ((config, "config"), (sim, "sim"), (profile, "operator")):
        if part is not None:
            walk(part, path)
    return "\n".join(parts)


def run_batch(
    paradigm: Paradigm,
    *,
    operator: OperatorProfile,
    seeds: Sequence[int],
    rate_hz: float = 100.0,
    max_time_s: float = 300.0,
    config: ControlConfig | None = None,
    sim: SimParams | None = None,
    on_done: Callable[[int, Metrics], None] | None = None,
) -> list[Metrics]:
    """Run ``len(seeds)`` whole trials at once; the metrics of each, in ``seeds`` order.

    ``config``, ``sim`` and ``operator`` may hold (N,) arrays in numeric fields, one value per
    run (:func:`stack`); the seeds seed each run's world and operator streams. ``on_done(i,
    metrics)`` hears of run ``i`` as soon as it ends (a study caches it and moves its progress
    bar), while the others go on.
    """
    if not num.BATCHES:
        raise RuntimeError("the batch engine runs on the pure Python core: SGM_ACCEL=0")
    if rate_hz <= 0 or not math.isfinite(rate_hz):
        raise ValueError("rate_hz must be a finite number > 0")
    n = len(seeds)
    if n < 1:
        raise ValueError("seeds: need at least one run")
    cfg = config or ControlConfig()
    dt = 1.0 / rate_hz
    world = SimWorld(scene=cfg.scene, params=sim)
    obs = world.reset(streams=Streams(seeds, site=WORLD_SITE))
    human = SimulatedOperator(operator, scene=cfg.scene)
    human.reset(streams=Streams([s + OPERATOR_SEED_OFFSET for s in seeds], site=OPERATOR_SITE))
    state = initial(cfg, tip=obs.tip, paradigm=paradigm)
    controls = (paradigm.alpha[0] < 1.0, paradigm.alpha[1] < 1.0, paradigm.alpha[2] < 1.0)
    force_device: Any = (0.0, 0.0, 0.0)
    tally = Tally(len(cfg.scene.items), runs=n)
    ids = np.arange(n)  # the runs still going, by their place in ``seeds``
    results: list[Metrics | None] = [None] * n

    def report(i: int, *, completed: bool) -> None:
        run = int(ids[i])
        results[run] = tally.metrics(cfg.scene, completed=completed, run=i)
        if on_done is not None:
            on_done(run, results[run])  # type: ignore[arg-type]

    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k in range(int(max_time_s * rate_hz) + 1):
            t = k * dt
            view = OperatorView(t, obs.tip_true, obs.items, obs.holding, controls, force_device)
            cmd = human.act(view, dt)
            r = episode_step(world, state, obs, cmd, config=cfg, dt=dt, t=t)
            tally.add(r.sample)  # per run (app.core.num)
            state, obs, force_device = r.state, r.obs, r.out.force_device
            if not num.any_(r.done):
                continue
            done = np.broadcast_to(np.asarray(r.done, dtype=bool), ids.shape)
            for i in np.flatnonzero(done):
                report(int(i), completed=True)
            # the runs that ended leave the batch: the others tick on without them
            going = np.flatnonzero(~done)
            ids = ids[going]
            if not going.size:
                break
            parts = (world, human, tally, state, obs, force_device, cfg)
            world, human, tally, state, obs, force_device, cfg = runs.keep(
                parts, going, n=len(done)
            )
    for j in range(len(ids)):  # out of time
        report(j, completed=False)
    return [m for m in results if m is not None]
