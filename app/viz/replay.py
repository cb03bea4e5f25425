"""Replay of a recorded trial in the 3D view: the recorded samples stand in for the live state.

Only the view changes: the control loop keeps running (the robot holds still without an
operator) and the scene returns to live when the replay ends.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Any

from app.study.samples import Sample


def _v(p: tuple[float, float, float]) -> list[float | None]:
    return [x if math.isfinite(x) else None for x in p]


def snapshot_of(s: Sample, *, tick: int) -> dict[str, Any]:
    """The fields of a live ``state`` snapshot that the 3D view draws, from one sample."""
    return {
        "tick": tick,
        "t": s.t,
        "paradigm": s.paradigm,
        "phase": s.phase,
        "item": s.item,
        "tip": _v(s.tip),
        "tip_true": _v(s.tip_true),
        "desired": list(s.desired),
        "goal": list(s.goal),
        "force": list(s.force),
        "items": [_v(p) for p in s.items],
        "gripper": s.gripper,
    }


@dataclass
class Replay:
    """A recorded trial and the sample on show."""

    trial_id: int
    samples: list[Sample]
    index: int = 0
    _times: list[float] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        if not self.samples:
            raise ValueError(f"trial {self.trial_id} has no recorded samples to replay")
        self._times = [s.t for s in self.samples]

    @property
    def duration(self) -> float:
        return self._times[-1] - self._times[0]

    def seek(self, t: float) -> float:
        """Show the last sample at or before ``t`` seconds into the trial; returns its time."""
        t0 = self._times[0]
        self.index = max(0, bisect.bisect_right(self._times, t0 + t) - 1)
        return self._times[self.index] - t0

    def snapshot(self) -> dict[str, Any]:
        # negative ticks never equal a live tick, so the view redraws on every seek
        return snapshot_of(self.samples[self.index], tick=-1 - self.index)
