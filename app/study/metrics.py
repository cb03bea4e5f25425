"""The paper's metrics, computed from recorded samples only.

One module serves ``sgm simulate``, the live console and the studies, so the same trial gives the
same numbers everywhere. Placement error is the xy distance of each cube to its target where it
came to rest after its last release (mm); execution time runs from the first sample to the task's
end; trajectory length integrates the tip speed (on the simulator's true tip when recorded,
otherwise on the measured tip smoothed over 0.1 s so tracker noise does not add length);
assistance is the time-mean of |f| (the paper's H); precision P is the mean xy distance of the
final cube positions to their targets (m).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

from app.core.scene import Scene
from app.core.vectors import Vec3
from app.study.samples import Sample


@dataclass(frozen=True, slots=True)
class Metrics:
    completed: bool
    execution_time_s: float
    placement_error_mm: list[float | None]
    placement_error_mean_mm: float | None
    trajectory_length_m: float
    assistance_mean_n: float
    precision_m: float | None
    phase_times_s: list[dict[str, float]]

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def _xy(a: Vec3, b: tuple[float, float]) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _smoothed(points: list[Vec3], window: int) -> list[Vec3]:
    if window <= 1:
        return points
    out: list[Vec3] = []
    acc = [0.0, 0.0, 0.0]
    for i, p in enumerate(points):
        for k in range(3):
            acc[k] += p[k]
        if i >= window:
            for k in range(3):
                acc[k] -= points[i - window][k]
        n = min(i + 1, window)
        out.append((acc[0] / n, acc[1] / n, acc[2] / n))
    return out


def path_length(samples: Sequence[Sample]) -> float:
    if len(samples) < 2:
        return 0.0
    if all(not math.isnan(s.tip_true[0]) for s in samples):
        pts = [s.tip_true for s in samples]
    else:
        dt = (samples[-1].t - samples[0].t) / (len(samples) - 1)
        pts = _smoothed([s.tip for s in samples], max(1, round(0.1 / dt)) if dt > 0 else 1)
    return sum(math.dist(pts[i], pts[i - 1]) for i in range(1, len(pts)))


def compute(samples: Sequence[Sample], scene: Scene, *, completed: bool | None = None) -> Metrics:
    """Metrics of one trial. ``completed`` defaults to: the task reached its end."""
    n = len(scene.items)
    if not samples:
        return Metrics(False, 0.0, [None] * n, None, 0.0, 0.0, None, [])
    done = samples[-1].phase == "done" if completed is None else completed
    t0 = samples[0].t
    duration = samples[-1].t - t0

    # placement: where each cube came to rest after its last release
    rest: list[Vec3 | None] = [None] * n
    released = [False] * n
    for s in samples:
        for i in range(n):
            st = s.item_status[i]
            if st in ("held", "falling"):
                released[i] = True
                rest[i] = None
            elif released[i] and rest[i] is None:
                rest[i] = s.items[i]
    errors: list[float | None] = [
        None if rest[i] is None else 1000.0 * _xy(rest[i], scene.targets[i].xy)  # type: ignore[arg-type]
        for i in range(n)
    ]
    valid = [e for e in errors if e is not None]
    final = samples[-1].items
    precision = sum(_xy(final[i], scene.targets[i].xy) for i in range(n)) / n if done else None

    force = [math.sqrt(s.force[0] ** 2 + s.force[1] ** 2 + s.force[2] ** 2) for s in samples]
    assistance = sum(force) / len(force)

    # time spent per item in each phase
    per_item: list[dict[str, float]] = [{} for _ in range(n)]
    for prev, cur in itertools.pairwise(samples):
        if prev.phase != "done":
            d = per_item[prev.item - 1]
            d[prev.phase] = d.get(prev.phase, 0.0) + (cur.t - prev.t)
    for d in per_item:
        d["total"] = sum(d.values())

    return Metrics(
        completed=done,
        execution_time_s=duration,
        placement_error_mm=errors,
        placement_error_mean_mm=sum(valid) / len(valid) if valid else None,
        trajectory_length_m=path_length(samples),
        assistance_mean_n=assistance,
        precision_m=precision,
        phase_times_s=per_item,
    )
