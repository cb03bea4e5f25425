"""Force Dimension omega/sigma/delta and the Novint Falcon, through ``forcedimension-core``.

The SDK's DHD layer (``from forcedimension_core import dhd``): ``dhd.open()`` returns the device
ID or -1, ``dhd.getPosition(out=[x, y, z])`` and ``dhd.getLinearVelocity(out=...)`` fill metres
and m/s in the device frame (x toward the user, z up), ``dhd.setForce([fx, fy, fz])`` sends N,
``dhd.getButton(index=i)`` reads a button, ``dhd.enableForce(True)`` turns the motors on.
"""

from __future__ import annotations

import importlib
from typing import Any

from app.core.vectors import Vec3
from app.devices.haptic import DeviceError, DeviceReading, missing_sdk


class ForceDimensionDevice:
    name = "forcedimension"
    has_force = True

    def __init__(self, *, buttons: int = 4) -> None:
        self.dhd: Any = None
        self.n_buttons = buttons
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]

    def open(self) -> None:
        try:
            self.dhd = importlib.import_module("forcedimension_core.dhd")
        except ImportError:
            raise missing_sdk("forcedimension", "forcedimension_core") from None
        if self.dhd.open() == -1:
            raise DeviceError(
                f"no Force Dimension device found ({self.dhd.errorGetLastStr()}): "
                "plug it in, switch it on and check its udev rule (docs/devices.md)"
            )
        self.dhd.enableForce(True)

    def read(self, dt: float) -> DeviceReading:
        self.dhd.getPosition(out=self.pos)
        self.dhd.getLinearVelocity(out=self.vel)
        buttons = tuple(bool(self.dhd.getButton(index=i)) for i in range(self.n_buttons))
        return DeviceReading(
            (self.pos[0], self.pos[1], self.pos[2]),
            (self.vel[0], self.vel[1], self.vel[2]),
            buttons,
        )

    def render(self, force: Vec3) -> None:
        if self.dhd is not None:
            self.dhd.setForce([force[0], force[1], force[2]])

    def close(self) -> None:
        if self.dhd is not None:
            self.dhd.setForce([0.0, 0.0, 0.0])
            self.dhd.close()
            self.dhd = None
