"""Soft magnetic gripper and the foam cubes.

A cube is captured when the gripper attracts and the tip comes within the capture radius of the
cube's top face. Inflating the gripper releases it only after a variable delay (the silicone has
to push the magnets apart), so the cube leaves the tip wherever the tip is by then, with the
tip's velocity, and falls onto the table: placement error is non-zero even under autonomy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from app.core import num
from app.core.draws import Rng, gauss, uniform
from app.core.messages import GripperEvent
from app.core.num import Flag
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
    """The held cube's index, or None; in a batch, per run, with -1 for none."""
    if items and num.is_batch(items[0].status):
        out = np.full(np.shape(items[0].status), -1)
        for i in range(len(items) - 1, -1, -1):
            out = np.where(items[i].status == "held", i, out)
        return out  # type: ignore[return-value]
    for i, it in enumerate(items):
        if it.status == "held":
            return i
    return None


def _merge(mask: Flag, new: Item, old: Item) -> Item:
    """``new if mask else old``, per run."""
    if not num.is_batch(mask):
        return new if mask else old

    def v(a: Vec3, b: Vec3) -> Vec3:
        return (num.where(mask, a[0], b[0]), num.where(mask, a[1], b[1]),
                num.where(mask, a[2], b[2]))  # fmt: skip

    return Item(
        v(new.pos, old.pos),
        num.where(mask, new.status, old.status),
        num.where(mask, new.release_in, old.release_in),
        num.where(mask, new.t0, old.t0),
        v(new.p0, old.p0),
        v(new.vel, old.vel),
    )


def step_items(
    items: tuple[Item, ...],
    *,
    gripper_on: Flag,
    tip: Vec3,
    tip_vel: Vec3,
    t: float,
    dt: float,
    cube: float,
    table_z: float,
    params: GripperParams,
    rng: Rng,
) -> tuple[tuple[Item, ...], list[GripperEvent]]:
    """Advance the cubes by ``dt`` given the gripper level and the (true) tip motion.

    Per run in a batch (:mod:`app.core.num`, :mod:`app.core.draws`); a batch reports no events.
    """
    events: list[GripperEvent] = []
    batch = num.is_batch(gripper_on) or any(num.is_batch(it.status) for it in items)
    holding: Flag = False  # a cube was held when the step began (none can be caught then)
    resting: Flag = True
    for it in items:
        holding = holding | (it.status == "held")
        resting = resting & (it.status == "table")
    if num.all_(num.not_(holding) & num.not_(gripper_on) & resting):
        return items, events  # cubes at rest and nothing to catch them: nothing changes
    out = list(items)
    rest_z = table_z - 0.5 * cube
    for i, it in enumerate(items):
        new = it
        held = it.status == "held"
        if num.any_(held):
            release_in = it.release_in
            waiting = num.isinf(release_in)
            starts = held & num.not_(gripper_on) & waiting
            delay = 0.0
            if num.any_(starts):
                lo, hi = params.release_delay_min_s, params.release_delay_max_s
                delay = uniform(rng, lo, hi, where=starts)
            release_in = num.where(gripper_on, math.inf, num.where(waiting, delay, release_in - dt))
            pos = (tip[0], tip[1], tip[2] + 0.5 * cube)
            lets_go = held & (release_in <= 0.0)
            kept = Item(pos, "held", release_in=release_in)
            if num.any_(lets_go):
                drop = num.maximum(rest_z - pos[2], 0.0)
                sd = params.release_scatter_m + params.scatter_per_drop * drop
                sx, sy = gauss(rng, 0.0, sd, where=lets_go), gauss(rng, 0.0, sd, where=lets_go)
                p0 = (pos[0] + sx, pos[1] + sy, pos[2])
                gone = Item(p0, "falling", t0=t + dt, p0=p0, vel=(tip_vel[0], tip_vel[1], 0.0))
                kept = _merge(lets_go, gone, kept)
                if not batch:
                    events.append(GripperEvent("released", i, p0))
            new = _merge(held, kept, new)
        falling = it.status == "falling"
        if num.any_(falling):
            tau = t + dt - it.t0
            x = it.p0[0] + it.vel[0] * tau
            y = it.p0[1] + it.vel[1] * tau
            z = it.p0[2] + 0.5 * GRAVITY * tau * tau
            landed = z >= rest_z
            fell = Item((x, y, z), "falling", t0=it.t0, p0=it.p0, vel=it.vel)
            if num.any_(landed & falling):
                fall = num.sqrt(2.0 * num.maximum(rest_z - it.p0[2], 0.0) / GRAVITY)
                pos = (it.p0[0] + it.vel[0] * fall, it.p0[1] + it.vel[1] * fall, rest_z)
                fell = _merge(landed, Item(pos), fell)
                if not batch:
                    events.append(GripperEvent("landed", i, pos))
            new = _merge(falling, fell, new)
        catch = (it.status == "table") & gripper_on & num.not_(holding)
        if num.any_(catch):
            top = (it.pos[0], it.pos[1], it.pos[2] - 0.5 * cube)
            caught = catch & (num.dist(top, tip) <= params.capture_radius_m)
            if num.any_(caught):
                grabbed = Item((tip[0], tip[1], tip[2] + 0.5 * cube), "held")
                new = _merge(caught, grabbed, new)
                holding = holding | caught
                if not batch:
                    events.append(GripperEvent("captured", i, grabbed.pos))
        out[i] = new
    return tuple(out), events
