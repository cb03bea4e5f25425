"""Soft magnetic gripper and the foam cubes.

A cube is captured when the gripper attracts and the tip comes within the capture radius of the
cube's top face. Inflating the gripper releases it only after a variable delay (the silicone has
to push the magnets apart), so the cube leaves the tip wherever the tip is by then, with the
tip's velocity, and falls onto the table: placement error is non-zero even under autonomy.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Literal

from app.core.messages import GripperEvent
from app.core.vectors import Vec3

Status = Literal["table", "held", "falling"]
GRAVITY = 9.81


@dataclass(frozen=True, slots=True, kw_only=True)
class GripperParams:
    capture_radius_m: float = 0.02
    release_delay_min_s: float = 0.15
    release_delay_max_s: float = 0.6
    release_scatter_m: float = 0.0015  # how the cube sits on the magnet when it lets go
    scatter_per_drop: float = 0.1  # extra scatter per metre of fall (a higher drop tumbles)


@dataclass(frozen=True, slots=True)
class Item:
    pos: Vec3  # centre of the cube
    status: Status = "table"
    release_in: float = math.inf  # held: seconds until the magnet lets go (inf: attracting)
    t0: float = 0.0  # falling: when it left the gripper
    p0: Vec3 = (0.0, 0.0, 0.0)  # falling: where it left the gripper
    vel: Vec3 = (0.0, 0.0, 0.0)  # falling: velocity it left with


def held_index(items: tuple[Item, ...]) -> int | None:
    for i, it in enumerate(items):
        if it.status == "held":
            return i
    return None


def step_items(
    items: tuple[Item, ...],
    *,
    gripper_on: bool,
    tip: Vec3,
    tip_vel: Vec3,
    t: float,
    dt: float,
    cube: float,
    table_z: float,
    params: GripperParams,
    rng: random.Random,
) -> tuple[tuple[Item, ...], list[GripperEvent]]:
    """Advance the cubes by ``dt`` given the gripper level and the (true) tip motion."""
    events: list[GripperEvent] = []
    holding = held_index(items)
    if holding is None and not gripper_on and all(it.status == "table" for it in items):
        return items, events  # cubes at rest and nothing to catch them: nothing changes
    out = list(items)
    rest_z = table_z - 0.5 * cube
    for i, it in enumerate(items):
        if it.status == "held":
            release_in = it.release_in
            if gripper_on:
                release_in = math.inf
            elif math.isinf(release_in):
                release_in = rng.uniform(params.release_delay_min_s, params.release_delay_max_s)
            else:
                release_in -= dt
            pos = (tip[0], tip[1], tip[2] + 0.5 * cube)
            if release_in <= 0.0:
                drop = max(rest_z - pos[2], 0.0)
                sd = params.release_scatter_m + params.scatter_per_drop * drop
                sx, sy = rng.gauss(0.0, sd), rng.gauss(0.0, sd)
                p0 = (pos[0] + sx, pos[1] + sy, pos[2])
                out[i] = Item(p0, "falling", t0=t + dt, p0=p0, vel=(tip_vel[0], tip_vel[1], 0.0))
                events.append(GripperEvent("released", i, p0))
            else:
                out[i] = Item(pos, "held", release_in=release_in)
        elif it.status == "falling":
            tau = t + dt - it.t0
            x = it.p0[0] + it.vel[0] * tau
            y = it.p0[1] + it.vel[1] * tau
            z = it.p0[2] + 0.5 * GRAVITY * tau * tau
            if z >= rest_z:
                fall = math.sqrt(2.0 * max(rest_z - it.p0[2], 0.0) / GRAVITY)
                pos = (it.p0[0] + it.vel[0] * fall, it.p0[1] + it.vel[1] * fall, rest_z)
                out[i] = Item(pos)
                events.append(GripperEvent("landed", i, pos))
            else:
                out[i] = Item((x, y, z), "falling", t0=it.t0, p0=it.p0, vel=it.vel)
        elif gripper_on and holding is None:
            top = (it.pos[0], it.pos[1], it.pos[2] - 0.5 * cube)
            if math.dist(top, tip) <= params.capture_radius_m:
                out[i] = Item((tip[0], tip[1], tip[2] + 0.5 * cube), "held")
                holding = i
                events.append(GripperEvent("captured", i, out[i].pos))
    return tuple(out), events
