"""The device adapters against stand-in SDK modules (no device is attached here).

Each stand-in has the real SDK's call names, argument shapes and units as their documentation
gives them (docs/devices.md); what these tests cannot show is that the hardware answers as
documented.
"""

from __future__ import annotations

import sys
import types
from typing import Any

import pytest

from app.devices.haptic import DeviceError, device_class


def _install(monkeypatch: pytest.MonkeyPatch, name: str, module: types.ModuleType) -> None:
    monkeypatch.setitem(sys.modules, name, module)


def test_forcedimension(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[Any] = []
    dhd = types.ModuleType("forcedimension_core.dhd")

    def get_position(out: list[float], ID: int = -1) -> int:
        out[:] = [0.01, -0.02, 0.03]  # metres
        return 0

    def get_velocity(out: list[float], ID: int = -1) -> int:
        out[:] = [0.1, 0.0, 0.0]
        return 0

    dhd.open = lambda: 0  # type: ignore[attr-defined]
    dhd.errorGetLastStr = lambda: "no device"  # type: ignore[attr-defined]
    dhd.enableForce = lambda enable, ID=-1: calls.append(("enable", enable))  # type: ignore[attr-defined]
    dhd.getPosition = get_position  # type: ignore[attr-defined]
    dhd.getLinearVelocity = get_velocity  # type: ignore[attr-defined]
    dhd.getButton = lambda index, ID=-1: index == 2  # type: ignore[attr-defined]
    dhd.setForce = lambda f, ID=-1: calls.append(("force", list(f)))  # type: ignore[attr-defined]
    dhd.close = lambda ID=-1: calls.append(("close",))  # type: ignore[attr-defined]
    pkg = types.ModuleType("forcedimension_core")
    pkg.dhd = dhd  # type: ignore[attr-defined]
    _install(monkeypatch, "forcedimension_core", pkg)
    _install(monkeypatch, "forcedimension_core.dhd", dhd)
    dev = device_class("falcon")()
    dev.open()
    r = dev.read(0.001)
    assert r.position == (0.01, -0.02, 0.03) and r.velocity == (0.1, 0.0, 0.0)
    assert r.buttons == (False, False, True, False)
    dev.render((1.0, 2.0, 3.0))
    dev.close()
    assert calls == [("enable", True), ("force", [1.0, 2.0, 3.0]), ("force", [0.0] * 3), ("close",)]
    dhd.open = lambda: -1  # type: ignore[attr-defined]
    with pytest.raises(DeviceError, match="plug it in"):
        device_class("forcedimension")().open()


def test_inverse3(monkeypatch: pytest.MonkeyPatch) -> None:
    sent: list[list[float]] = []
    api = types.ModuleType("HaplyHardwareAPI")

    class Inverse3:
        def __init__(self, stream: object) -> None:
            self.stream = stream

        def device_wakeup_dict(self) -> dict[str, int]:
            return {"device_id": 7}

        def end_effector_force(self, forces: list[float]) -> tuple[list[float], list[float]]:
            sent.append(list(forces))
            return [0.1, 0.2, 0.3], [0.0, 0.0, -0.1]

    api.detect_inverse3s = lambda: ["/dev/ttyACM0"]  # type: ignore[attr-defined]
    api.SerialStream = lambda port: port  # type: ignore[attr-defined]
    api.Inverse3 = Inverse3  # type: ignore[attr-defined]
    _install(monkeypatch, "HaplyHardwareAPI", api)
    dev = device_class("inverse3")()
    dev.open()
    dev.render((1.0, 0.0, 0.0))
    r = dev.read(0.001)
    assert r.position == (0.1, 0.2, 0.3) and r.velocity == (0.0, 0.0, -0.1)
    dev.close()
    assert sent == [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    api.detect_inverse3s = lambda: []  # type: ignore[attr-defined]
    with pytest.raises(DeviceError, match="no Inverse3"):
        device_class("inverse3")().open()


def test_gamepad_rumbles_with_the_force(monkeypatch: pytest.MonkeyPatch) -> None:
    rumbles: list[Any] = []

    class Joystick:
        def __init__(self, index: int) -> None:
            self.index = index

        def init(self) -> None: ...
        def get_numaxes(self) -> int:
            return 4

        def get_axis(self, i: int) -> float:
            return [0.5, -0.25, 0.0, 1.0][i]

        def get_numbuttons(self) -> int:
            return 4

        def get_button(self, i: int) -> int:
            return int(i == 0)

        def rumble(self, low_frequency: float, high_frequency: float, duration: int) -> bool:
            rumbles.append((low_frequency, high_frequency, duration))
            return True

        def stop_rumble(self) -> None:
            rumbles.append("stop")

    pg = types.ModuleType("pygame")
    pg.init = lambda: None  # type: ignore[attr-defined]
    pg.joystick = types.SimpleNamespace(  # type: ignore[attr-defined]
        init=lambda: None, get_count=lambda: 1, Joystick=Joystick
    )
    pg.event = types.SimpleNamespace(pump=lambda: None)  # type: ignore[attr-defined]
    _install(monkeypatch, "pygame", pg)
    dev = device_class("gamepad")()
    dev.open()
    r = dev.read(0.01)
    assert r.position == (0.5, -0.25, 1.0) and r.buttons == (True, False, False, False)
    dev.render((3.5, 0.0, 0.0))
    dev.close()
    assert rumbles == [(0.5, 0.5, 200), "stop"]


def test_spacemouse_reads_translation_reports(monkeypatch: pytest.MonkeyPatch) -> None:
    reports = [[1, 94, 1, 0xA2, 0xFE, 0, 0], [3, 2], []]  # x 350, y -350, z 0; right button

    class Device:
        def open_path(self, path: bytes) -> None:
            self.path = path

        def set_nonblocking(self, flag: int) -> int:
            return 0

        def read(self, size: int) -> list[int]:
            return reports.pop(0) if reports else []

        def close(self) -> None: ...

    hid = types.ModuleType("hid")
    hid.enumerate = lambda *a: [{"vendor_id": 0x256F, "product_id": 0xC635, "path": b"p"}]  # type: ignore[attr-defined]
    hid.device = Device  # type: ignore[attr-defined]
    _install(monkeypatch, "hid", hid)
    dev = device_class("spacemouse")()
    dev.open()
    r = dev.read(0.01)
    assert r.position == (350.0, -350.0, 0.0) and r.buttons == (False, True)
    dev.close()
