"""What the paper's two laws share: a force of some magnitude from the tip toward the goal.

Such a field depends on the distance to the goal only, so the energy it stores between two
points is the integral of its magnitude over the distance (:func:`potential_change`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from app.control.guidance.law import finite_or_none
from app.core.kernel import per_run
from app.core.vectors import Vec3


@per_run
def toward(goal: Vec3, tip: Vec3, magnitude: float) -> Vec3:
    """A force of ``magnitude`` from the tip toward the goal (per run in a batch)."""
    (gx, gy, gz), (tx, ty, tz) = goal, tip
    dx, dy, dz = gx - tx, gy - ty, gz - tz
    m = math.sqrt(dx * dx + dy * dy + dz * dz)
    if m <= 1e-9 or magnitude <= 0.0:
        return (0.0, 0.0, 0.0)
    s = magnitude / m
    return (dx * s, dy * s, dz * s)


def dist(a: Vec3, b: Vec3) -> float:
    dx, dy, dz = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


def norm(v: Vec3) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def potential_change(magnitude_at: Callable[[float], float], goal: Vec3, a: Vec3, b: Vec3) -> float:
    """Energy (J) a field of |f| = ``magnitude_at(m)`` toward ``goal`` stores from ``a`` to ``b``:
    the integral of |f| over the distance (Simpson's rule: exact for the linear parts)."""
    m0, m1 = dist(goal, a), dist(goal, b)
    mid = magnitude_at(0.5 * (m0 + m1))
    return (magnitude_at(m0) + 4.0 * mid + magnitude_at(m1)) / 6.0 * (m1 - m0)


def wire(
    name: str, goal: Vec3, anchor: Vec3, *, k: float = 0.0, f_max: float = 0.0,
    damping: float = 0.0, th_d: float = 0.0, speed: float = 0.0, magnitude: float = 0.0,
    window: int = 1,
) -> dict[str, object]:  # fmt: skip
    """The wire form the paper's laws share (protocol 1's ``law`` object: every key, always)."""
    return {
        "guidance": name,
        "goal": list(goal),
        "anchor": finite_or_none(anchor),
        "k": k,
        "f_max": f_max,
        "damping": damping,
        "th_d": th_d,
        "speed": speed,
        "magnitude": magnitude,
        "window": window,
    }
