"""Cost of the control-plus-simulation tick, and real-time factors of headless runs."""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor

from app.control.paradigms import PRESETS, SLUGS
from app.study.trial import run_trial


def _trial(job: tuple[str, str, int]) -> tuple[float, float]:
    slug, op, seed = job
    t0 = time.perf_counter()
    r = run_trial(PRESETS[slug], operator=op, seed=seed)
    return r.metrics.execution_time_s, time.perf_counter() - t0


def run(*, quick: bool = False) -> list[tuple[str, str]]:
    jobs = [(s, op, seed) for s in SLUGS for op in ("expert", "naive") for seed in range(2)]
    if quick:
        jobs = jobs[:4]
    _trial(jobs[0])  # warm imports and caches
    sim = wall = 0.0
    ticks = 0
    for job in jobs:
        s, w = _trial(job)
        sim, wall, ticks = sim + s, wall + w, ticks + round(s * 100)
    rows = [
        ("tick (operator + control + simulator + recording)", f"{1e6 * wall / ticks:.1f} us"),
        ("one headless run at 100 Hz, real-time factor", f"{sim / wall:.0f}x"),
    ]
    workers = os.cpu_count() or 1
    batch = jobs * (1 if quick else 2)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        total = sum(s for s, _ in pool.map(_trial, batch, chunksize=2))
    elapsed = time.perf_counter() - t0
    label = f"{len(batch)} runs on {workers} processes, aggregate real-time factor"
    rows.append((label, f"{total / elapsed:.0f}x"))
    return rows


if __name__ == "__main__":
    for label, value in run():
        print(f"{label:<70} {value}")
