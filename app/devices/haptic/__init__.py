"""Input devices a bridge drives: haptic arms, a gamepad, a 3D mouse, and a simulated one.

Each device is a :class:`HapticDevice`: it reads the handle (device frame, the SDK's units)
and renders a force (N, device frame; devices without force ignore it). Adapters import their
SDK only when chosen (:func:`open_device`), so the package installs without any of them; a
missing SDK or an absent device is a :class:`DeviceError` with one line that says what to do.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Protocol

from app.core.vectors import ZERO, Vec3


class DeviceError(RuntimeError):
    """A device that cannot be used: missing SDK, not plugged in, refused by its driver."""


@dataclass(frozen=True, slots=True)
class DeviceReading:
    """One sample of the handle, device frame, the device's own units."""

    position: Vec3
    velocity: Vec3 | None = None  # when the SDK measures it; else the bridge differentiates
    buttons: tuple[bool, ...] = field(default=())


class HapticDevice(Protocol):
    """What the bridge needs of a device (lerobot-style: one small abstract, one mock)."""

    name: str
    has_force: bool

    def open(self) -> None:
        """Connect; :class:`DeviceError` when the SDK or the device is missing."""
        ...

    def read(self, dt: float) -> DeviceReading:
        """The latest sample; ``dt`` is the time since the previous read (for simulations)."""
        ...

    def render(self, force: Vec3) -> None:
        """Apply ``force`` (N, device frame) until the next call."""
        ...

    def close(self) -> None:
        """Force to zero, then release the device (called on every exit path)."""
        ...


class MockDevice:
    """A device that replays positions and records forces: the tests' stand-in."""

    name = "mock"
    has_force = True

    def __init__(self, positions: list[Vec3] | None = None) -> None:
        self.positions = positions or [ZERO]
        self.forces: list[Vec3] = []
        self.n = 0
        self.opened = self.closed = False

    def open(self) -> None:
        self.opened = True

    def read(self, dt: float) -> DeviceReading:
        p = self.positions[min(self.n, len(self.positions) - 1)]
        self.n += 1
        return DeviceReading(p)

    def render(self, force: Vec3) -> None:
        self.forces.append(force)

    def close(self) -> None:
        self.forces.append(ZERO)
        self.closed = True


# name -> (module, class, pip extra); aliases share an adapter
ADAPTERS: dict[str, tuple[str, str, str | None]] = {
    "simulated": ("app.devices.haptic.simulated", "SimulatedHapticDevice", None),
    "forcedimension": (
        "app.devices.haptic.forcedimension",
        "ForceDimensionDevice",
        "forcedimension",
    ),
    "falcon": ("app.devices.haptic.forcedimension", "ForceDimensionDevice", "forcedimension"),
    "inverse3": ("app.devices.haptic.inverse3", "Inverse3Device", "inverse3"),
    "gamepad": ("app.devices.haptic.gamepad", "GamepadDevice", "gamepad"),
    "spacemouse": ("app.devices.haptic.spacemouse", "SpaceMouseDevice", "spacemouse"),
}
DEVICES: tuple[str, ...] = tuple(ADAPTERS)


def device_class(name: str) -> type:
    """The adapter class of ``name`` (its module imports the SDK lazily, in ``open``)."""
    if name not in ADAPTERS:
        raise DeviceError(f"unknown device {name!r}; choose one of {', '.join(DEVICES)}")
    module, cls, _ = ADAPTERS[name]
    found: type = getattr(importlib.import_module(module), cls)
    return found


def missing_sdk(device: str, module: str) -> DeviceError:
    """The one line for an SDK that is not installed."""
    extra = ADAPTERS[device][2]
    return DeviceError(
        f"the {device} device needs the Python module {module!r}: "
        f"pip install 'sgm-console[{extra}]' (docs/devices.md)"
    )
