"""Corridor: a line virtual fixture along the segment from where the phase began to the goal.

The tip is pulled back onto the segment, not toward the goal: along the segment the operator
moves freely. With d the tip's offset from the nearest point of the segment,
F = -k d - b (v . u) u (u = d / |d|: damping along the offset only), capped at |F| <= f_max.
The spring part is the gradient of k |d|^2 / 2 (the squared distance to a segment, a convex set),
so the field stores energy like a spring; the damping stores none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from app.control.guidance.law import Context, ForceLaw, finite_or_none, vec
from app.core import num
from app.core.kernel import per_run
from app.core.num import Real
from app.core.vectors import Vec3


@dataclass(frozen=True, slots=True, kw_only=True)
class CorridorParams:
    k: float = 100.0  # N/m: 1 cm off the line is 1 N
    f_max: float = 7.0  # N (the paper's cap on any guidance force)
    damping: float = 0.0  # N s/m, along the offset

    def __post_init__(self) -> None:
        for name in ("k", "f_max", "damping"):
            if not num.all_(getattr(self, name) >= 0.0):  # (NaN fails too; per run in a batch)
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


def offset(start: Vec3, goal: Vec3, point: Vec3) -> Vec3:
    """d: the point less the nearest point of the segment from start to goal."""
    (sx, sy, sz), (gx, gy, gz), (px, py, pz) = start, goal, point
    ux, uy, uz = gx - sx, gy - sy, gz - sz
    length2 = ux * ux + uy * uy + uz * uz
    along = ((px - sx) * ux + (py - sy) * uy + (pz - sz) * uz) / length2 if length2 > 0.0 else 1.0
    along = 0.0 if along < 0.0 else (1.0 if along > 1.0 else along)  # the nearest point's place
    return (px - (sx + along * ux), py - (sy + along * uy), pz - (sz + along * uz))


@per_run
def corridor_force(start: Vec3, goal: Vec3, tip: Vec3, velocity: Vec3, p: CorridorParams) -> Vec3:
    """The force with the segment from start to goal, the tip and its velocity (per run in a
    batch)."""
    dx, dy, dz = offset(start, goal, tip)
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    if d <= 1e-9:
        return (0.0, 0.0, 0.0)
    vx, vy, vz = velocity
    rate = (vx * dx + vy * dy + vz * dz) / d  # how fast the offset grows, m/s
    scale = -(p.k + p.damping * rate / d)
    fx, fy, fz = scale * dx, scale * dy, scale * dz
    f = math.sqrt(fx * fx + fy * fy + fz * fz)
    if f > p.f_max:
        fx, fy, fz = fx * p.f_max / f, fy * p.f_max / f, fz * p.f_max / f
    return (fx, fy, fz)


@dataclass(frozen=True, slots=True)
class CorridorForce:
    """The corridor in force: the server's segment, velocity and parameters."""

    start: Vec3
    goal: Vec3
    anchor: Vec3
    velocity: Vec3
    params: CorridorParams

    @property
    def guidance(self) -> str:
        return "corridor"

    def force_at(self, point: Vec3) -> Vec3:
        return corridor_force(self.start, self.goal, point, self.velocity, self.params)

    def potential_change(self, start: Vec3, end: Vec3) -> float:
        return self._potential(end) - self._potential(start)

    def _potential(self, point: Vec3) -> float:
        """The spring's energy at ``point``: k d^2 / 2, linear in d past the cap."""
        dx, dy, dz = offset(self.start, self.goal, point)
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        k, f_max = self.params.k, self.params.f_max
        knee = f_max / k if k > 0.0 else math.inf
        if d <= knee:
            return 0.5 * k * d * d
        return 0.5 * k * knee * knee + f_max * (d - knee)

    def wire(self) -> dict[str, object]:
        p = self.params
        return {
            "guidance": "corridor",
            "goal": list(self.goal),
            "anchor": finite_or_none(self.anchor),
            "start": list(self.start),
            "velocity": list(self.velocity),
            "k": p.k,
            "f_max": p.f_max,
            "damping": p.damping,
        }


class Corridor:
    name = "corridor"
    key = "corridor"

    def defaults(self) -> CorridorParams:
        return CorridorParams()

    def start(self) -> None:
        return None  # no state: the tick's context is all it needs

    def step(self, state: None, ctx: Context, params: CorridorParams) -> tuple[None, Vec3, Real]:
        return None, corridor_force(ctx.start, ctx.goal, ctx.tip, ctx.velocity, params), params.k

    def in_force(self, state: None, ctx: Context, params: CorridorParams, force: Vec3) -> ForceLaw:
        return CorridorForce(ctx.start, ctx.goal, ctx.tip, ctx.velocity, params)

    def from_wire(self, d: dict[str, Any]) -> ForceLaw:
        params = CorridorParams(
            k=float(d["k"]), f_max=float(d["f_max"]), damping=float(d["damping"])
        )
        return CorridorForce(
            vec(d["start"]), vec(d["goal"]), vec(d["anchor"]), vec(d["velocity"]), params
        )
