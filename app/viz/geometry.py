"""Where everything that moves is drawn, from one sample: the robot's body, the gripper, the
cubes, the goal and the blue assistance arrow, in the z-up world frame.

Pure and free of viser, so the 3D view (app/viz/scene.py) and the MCAP export's scene
(app/lab/mcap_export.py) draw the same things in the same places. World frame: z up with the
robot base 0.76 m above the floor, i.e. the base frame (z down) rotated by pi about x:
``world = (x, -y, 0.76 - z)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from app.core.vectors import Vec3
from app.episode.samples import Sample

BASE_HEIGHT = 0.76  # m above the floor
FORCE_SCALE = 0.03  # m of arrow per newton
BLUE = (30, 110, 255)


def to_world(p: Sequence[float | None]) -> Vec3:
    """Robot base frame (z down) to the view's z-up world frame."""
    x, y, z = (float("nan") if v is None else float(v) for v in p)
    return (x, -y, BASE_HEIGHT - z)


def force_to_world(f: Sequence[float]) -> Vec3:
    """A free vector: the same rotation, no offset."""
    return (float(f[0]), -float(f[1]), -float(f[2]))


def rgb(hex_color: str) -> tuple[int, int, int]:
    """``#rrggbb`` as three 0-255 channels."""
    h = hex_color.lstrip("#")
    return (int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16))


def frame_geometry(s: Sample) -> dict[str, Any]:
    """World-frame positions of everything that moves, from one sample (pure).

    The simulator's true tip where there is one; the measured tip on hardware (NaN truth).
    """
    tip = to_world(s.tip_true if math.isfinite(s.tip_true[0]) else s.tip)
    force = force_to_world(s.force)
    head = tuple(tip[i] + FORCE_SCALE * force[i] for i in range(3))
    return {
        "body": np.array([(0.0, 0.0, BASE_HEIGHT), tip], dtype=np.float32),
        "tip": tip,
        "goal": to_world(s.goal),
        "desired": to_world(s.desired),
        "items": [to_world(p) for p in s.items],
        "arrow": np.array([[tip, head]], dtype=np.float32),
        "force_n": math.sqrt(sum(x * x for x in s.force)),
    }
