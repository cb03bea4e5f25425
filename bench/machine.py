"""The machine's speed today, as one figure to quote beside a wall time.

The development VMs here differ by up to 4x from day to day, so a time on its own says little:
``make test`` and ``python -m bench`` print this reference first, and the README quotes it
beside their figures. The workload is fixed pure Python (integer arithmetic and a dict, no
numpy, no I/O), which is what the test suite and the pure core spend most of their CPU on; the
least of a few repeats, as another process may take the CPU for a moment.
"""

from __future__ import annotations

import time

STEPS = 1_000_000


def _workload(steps: int) -> int:
    seen: dict[int, int] = {}
    acc = 0
    for i in range(steps):
        acc = (acc * 31 + i) % 1_000_003
        seen[acc & 1023] = i
    return acc + len(seen)


def reference_s(*, repeats: int = 3, steps: int = STEPS) -> float:
    """CPU seconds of the fixed workload, the least of ``repeats`` runs."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        _workload(steps)
        best = min(best, time.process_time() - t0)
    return best


def line() -> str:
    return (
        f"machine reference: {reference_s():.3f} s CPU for a fixed pure-Python workload "
        f"(bench/machine.py; lower is faster; quote it beside a wall time)"
    )


if __name__ == "__main__":
    print(line())
