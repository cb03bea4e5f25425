"""Plain 3-vectors: tuples, because the scalar tick is faster on them than on numpy arrays."""

from __future__ import annotations

Vec3 = tuple[float, float, float]
ZERO: Vec3 = (0.0, 0.0, 0.0)
