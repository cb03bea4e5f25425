"""A 3Dconnexion SpaceMouse through ``hidapi`` (the ``hid`` module): rate mode, no force.

``hid.enumerate()`` lists HID devices (``vendor_id``, ``product_id``, ``path``); a
``hid.device()`` opened with ``open_path(path)`` and ``set_nonblocking(1)`` returns reports from
``read(64)``: report 1 carries the translation as three little-endian int16 (about +-350
counts), report 3 the buttons as a bit mask.
"""

from __future__ import annotations

import importlib
from typing import Any

from app.core.vectors import Vec3
from app.devices.haptic import DeviceError, DeviceReading, missing_sdk

VENDORS = (0x046D, 0x256F)  # Logitech-era and 3Dconnexion's own vendor IDs


def _int16(lo: int, hi: int) -> int:
    v = lo | (hi << 8)
    return v - 65536 if v >= 32768 else v


class SpaceMouseDevice:
    name = "spacemouse"
    has_force = False

    def __init__(self) -> None:
        self.dev: Any = None
        self.pos: Vec3 = (0.0, 0.0, 0.0)
        self.buttons: tuple[bool, ...] = (False, False)

    def open(self) -> None:
        try:
            hid = importlib.import_module("hid")
        except ImportError:
            raise missing_sdk("spacemouse", "hid") from None
        found = [d for d in hid.enumerate() if d["vendor_id"] in VENDORS]
        if not found:
            raise DeviceError(
                "no SpaceMouse found: plug it in and allow your user to read it "
                "(a udev rule for hidraw; docs/devices.md)"
            )
        self.dev = hid.device()
        self.dev.open_path(found[0]["path"])
        self.dev.set_nonblocking(1)

    def read(self, dt: float) -> DeviceReading:
        while True:
            data = self.dev.read(64)
            if not data:
                break
            if data[0] == 1 and len(data) >= 7:
                self.pos = (
                    float(_int16(data[1], data[2])),
                    float(_int16(data[3], data[4])),
                    float(_int16(data[5], data[6])),
                )
            elif data[0] == 3 and len(data) >= 2:
                self.buttons = (bool(data[1] & 1), bool(data[1] & 2))
        return DeviceReading(self.pos, None, self.buttons)

    def render(self, force: Vec3) -> None:
        """No force channel."""

    def close(self) -> None:
        if self.dev is not None:
            self.dev.close()
            self.dev = None
