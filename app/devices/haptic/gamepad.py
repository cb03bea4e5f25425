"""A gamepad through pygame (SDL): sticks in rate mode, the force as rumble.

``pygame.joystick.Joystick(0)`` after ``pygame.init()``; ``get_axis(i)`` in [-1, 1],
``get_button(i)``; ``rumble(low_frequency, high_frequency, duration)`` with intensities in
[0, 1] and milliseconds (pygame 2.0.2 and later) renders |f| / f_max, as there is no direction.
"""

from __future__ import annotations

import importlib
import math
from typing import Any

from app.core.vectors import Vec3
from app.devices.haptic import DeviceError, DeviceReading, missing_sdk

AXES = (0, 1, 3)  # left stick x, y; right stick y
MAX_FORCE = 7.0  # N that is full rumble


class GamepadDevice:
    name = "gamepad"
    has_force = True

    def __init__(self, *, index: int = 0, buttons: int = 4) -> None:
        self.pg: Any = None
        self.js: Any = None
        self.index, self.n_buttons = index, buttons
        self.level = 0.0

    def open(self) -> None:
        try:
            self.pg = importlib.import_module("pygame")
        except ImportError:
            raise missing_sdk("gamepad", "pygame") from None
        self.pg.init()
        self.pg.joystick.init()
        if self.pg.joystick.get_count() <= self.index:
            raise DeviceError("no gamepad found: plug one in (SDL sees none; docs/devices.md)")
        self.js = self.pg.joystick.Joystick(self.index)
        self.js.init()

    def read(self, dt: float) -> DeviceReading:
        self.pg.event.pump()
        n = self.js.get_numaxes()
        pos = [float(self.js.get_axis(a)) if a < n else 0.0 for a in AXES]
        nb = min(self.n_buttons, self.js.get_numbuttons())
        return DeviceReading(
            (pos[0], pos[1], pos[2]), None, tuple(bool(self.js.get_button(i)) for i in range(nb))
        )

    def render(self, force: Vec3) -> None:
        level = min(1.0, math.sqrt(sum(f * f for f in force)) / MAX_FORCE)
        if self.js is None or abs(level - self.level) < 0.02:
            return  # rumble calls are slow; only changes are sent
        self.level = level
        if level <= 0.0:
            self.js.stop_rumble()
        else:
            self.js.rumble(level, level, 200)

    def close(self) -> None:
        if self.js is not None:
            self.js.stop_rumble()
            self.js = None
