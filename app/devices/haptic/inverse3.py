"""Haply Inverse3, through its Python API (``HaplyHardwareAPI``).

``HaplyHardwareAPI.detect_inverse3s()`` lists the serial ports, ``SerialStream(port)`` opens
one, ``Inverse3(stream).device_wakeup_dict()`` starts it, and each
``end_effector_force([fx, fy, fz])`` sends a force (N) and returns ``(position, velocity)`` in
metres and m/s: one call per sample, so the force rendered is always the one of the last call.
"""

from __future__ import annotations

import importlib
from typing import Any

from app.core.vectors import ZERO, Vec3
from app.devices.haptic import DeviceError, DeviceReading, missing_sdk


class Inverse3Device:
    name = "inverse3"
    has_force = True

    def __init__(self) -> None:
        self.device: Any = None
        self.force: Vec3 = ZERO

    def open(self) -> None:
        try:
            api = importlib.import_module("HaplyHardwareAPI")
        except ImportError:
            raise missing_sdk("inverse3", "HaplyHardwareAPI") from None
        ports = api.detect_inverse3s()
        if not ports:
            raise DeviceError(
                "no Inverse3 found: plug it in, power it and give your user the serial port "
                "(the dialout group on Linux; docs/devices.md)"
            )
        self.device = api.Inverse3(api.SerialStream(ports[0]))
        self.device.device_wakeup_dict()

    def read(self, dt: float) -> DeviceReading:
        position, velocity = self.device.end_effector_force(list(self.force))
        return DeviceReading(
            (float(position[0]), float(position[1]), float(position[2])),
            (float(velocity[0]), float(velocity[1]), float(velocity[2])),
        )

    def render(self, force: Vec3) -> None:
        self.force = force  # sent with the next read, as the API pairs them

    def close(self) -> None:
        if self.device is not None:
            self.device.end_effector_force([0.0, 0.0, 0.0])
            self.device = None
