"""Wall time of one headless trial, of a batch of 192 trials and of the default tuning study.

The tuning study is the paper's 2^6 x 3 = 192 assist-as-needed runs with the naive operator,
through the study engine (process pool, no cache) and the whole analysis (ANOVA, findings); the
target is 30 s on a 2-core machine.
"""

from __future__ import annotations

import os
import time

from app.control.paradigms import PRESETS, SLUGS
from app.study import engine, reports
from app.study.spec import builtin
from app.study.trial import run_trial


def run(*, quick: bool = False) -> list[tuple[str, str]]:
    rows: list[tuple[str, str]] = []
    workers = os.cpu_count() or 1
    t0 = time.perf_counter()
    r = run_trial(PRESETS["assist-as-needed"], operator="naive", seed=0)
    one = time.perf_counter() - t0
    rows.append(
        (
            f"one headless trial (assist-as-needed, naive, {r.metrics.execution_time_s:.0f} s sim)",
            f"{one:.2f} s",
        )
    )

    spec = builtin("tune")
    if quick:
        spec = spec.model_copy(update={"reps": 1})
    runs = engine.run_specs(spec)
    # a batch of as many trials over all six paradigms and both operators, paired seeds
    batch = [
        engine.RunSpec(i, i, 0, p.name, p.alpha, p.guidance, op, i)
        for i, (p, op) in enumerate(
            (PRESETS[SLUGS[k % 6]], ("expert", "naive")[k // 6 % 2]) for k in range(len(runs))
        )
    ]
    t0 = time.perf_counter()
    engine.run(batch, workers=workers)
    rows.append(
        (
            f"batch of {len(batch)} trials, 6 paradigms x 2 operators, {workers} processes",
            f"{time.perf_counter() - t0:.1f} s",
        )
    )

    t0 = time.perf_counter()
    out = engine.run(runs, workers=workers)
    t_runs = time.perf_counter() - t0
    result = reports.analyse(spec, out.records)
    total = time.perf_counter() - t0
    rows.append(
        (f"default tuning study: {len(runs)} runs on {workers} processes", f"{t_runs:.1f} s")
    )
    rows.append(("  ... plus ANOVA and findings (target: 30 s)", f"{total:.1f} s"))
    held = sum(bool(f["holds"]) for f in result.findings)
    rows.append(("  paper's tuning claims that hold", f"{held} of {len(result.findings)}"))
    return rows


if __name__ == "__main__":
    for label, value in run():
        print(f"{label:<70} {value}")
