"""One recorded row per control tick, and the column layout every consumer shares.

The same columns go to CSV, the database, MCAP and the metrics, so they are defined once here.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from app.control.goals import PHASES
from app.control.tick import ControllerState, TickOutput
from app.core.messages import Observation
from app.core.vectors import Vec3

NAN3: Vec3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class Sample:
    t: float
    tip: Vec3  # measured
    tip_true: Vec3  # simulator truth (NaN on hardware)
    desired: Vec3
    command: Vec3  # operator's command c in the base frame
    device: Vec3  # raw device vector
    force: Vec3
    goal: Vec3
    phase: str
    item: int
    gripper: bool
    grasped: bool
    holding: int | None
    items: tuple[Vec3, ...]
    item_status: tuple[str, ...]
    paradigm: str
    alpha: Vec3
    stiffness: float
    lateness_ms: float = 0.0


def record(
    *,
    t: float,
    obs: Observation,
    out: TickOutput,
    state: ControllerState,
    device: Vec3,
    gripper: bool,
    grasped: bool,
    item_status: tuple[str, ...],
    lateness_ms: float = 0.0,
) -> Sample:
    """The row of one tick, from what the tick saw (``obs``) and what it produced."""
    return Sample(
        t=t,
        tip=obs.tip,
        tip_true=obs.tip_true,
        desired=out.desired,
        command=state.cmd,
        device=device,
        force=out.force,
        goal=out.goal,
        phase=out.phase,
        item=out.item,
        gripper=gripper,
        grasped=grasped,
        holding=obs.holding,
        items=obs.items,
        item_status=item_status,
        paradigm=state.paradigm.name,
        alpha=state.alpha,
        stiffness=out.stiffness,
        lateness_ms=lateness_ms,
    )


def columns(n_items: int) -> list[str]:
    cols = ["t"]
    for name in ("tip", "tip_true", "desired", "command", "device", "force", "goal"):
        cols += [f"{name}_x", f"{name}_y", f"{name}_z"]
    cols += ["phase", "item", "gripper", "grasped", "holding"]
    for i in range(n_items):
        cols += [f"item{i + 1}_x", f"item{i + 1}_y", f"item{i + 1}_z", f"item{i + 1}_status"]
    cols += ["paradigm", "alpha_x", "alpha_y", "alpha_z", "stiffness", "lateness_ms"]
    return cols


def row(s: Sample) -> list[object]:
    r: list[object] = [s.t, *s.tip, *s.tip_true, *s.desired, *s.command, *s.device]
    r += [*s.force, *s.goal, s.phase, s.item, int(s.gripper), int(s.grasped)]
    r.append("" if s.holding is None else s.holding + 1)
    for pos, status in zip(s.items, s.item_status, strict=True):
        r += [*pos, status]
    r += [s.paradigm, *s.alpha, s.stiffness, s.lateness_ms]
    return r


def from_row(values: Sequence[object], n_items: int) -> Sample:
    """Inverse of :func:`row` (values may be strings, as read from CSV)."""
    v = list(values)

    def f(i: int) -> float:
        x = v[i]
        return float(x) if x not in ("", None) else math.nan  # type: ignore[arg-type]

    def v3(i: int) -> Vec3:
        return (f(i), f(i + 1), f(i + 2))

    k = 1 + 7 * 3
    phase = str(v[k])
    if phase not in PHASES:
        raise ValueError(f"unknown phase {phase!r}")
    holding = v[k + 4]
    items, status = [], []
    j = k + 5
    for _ in range(n_items):
        items.append(v3(j))
        status.append(str(v[j + 3]))
        j += 4
    return Sample(
        t=f(0),
        tip=v3(1),
        tip_true=v3(4),
        desired=v3(7),
        command=v3(10),
        device=v3(13),
        force=v3(16),
        goal=v3(19),
        phase=phase,
        item=int(float(v[k + 1])),  # type: ignore[arg-type]
        gripper=bool(int(float(v[k + 2]))),  # type: ignore[arg-type]
        grasped=bool(int(float(v[k + 3]))),  # type: ignore[arg-type]
        holding=None if holding in ("", None) else int(float(holding)) - 1,  # type: ignore[arg-type]
        items=tuple(items),
        item_status=tuple(status),
        paradigm=str(v[j]),
        alpha=v3(j + 1),
        stiffness=f(j + 4),
        lateness_ms=f(j + 5),
    )


def to_csv(samples: Iterable[Sample], n_items: int) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns(n_items))
    for s in samples:
        w.writerow(row(s))
    return buf.getvalue()


def from_csv(text: str) -> list[Sample]:
    rd = csv.reader(io.StringIO(text))
    header = next(rd)
    n_items = sum(1 for c in header if c.endswith("_status"))
    return [from_row(r, n_items) for r in rd]
