"""Choosing the robot backend from the settings, and its health in /api/health."""

from __future__ import annotations

import httpx
import pytest
from pydantic import ValidationError

from app.config import Settings
from app.core.scene import Scene
from app.devices.factory import open_robot
from app.devices.fake_mcu import FakeMcu
from app.sim.world import SimWorld


def test_settings_refuse_incomplete_hardware() -> None:
    with pytest.raises(ValidationError, match="serial_url"):
        Settings(robot="hardware")
    with pytest.raises(ValidationError, match="grasp sensor"):
        Settings(robot="hardware", serial_url="/dev/ttyUSB0", use_grasp_sensor=True)
    assert isinstance(open_robot(Settings(), scene=Scene()), SimWorld)


def test_the_console_serves_the_hardware_backend(live_server_factory, free_port) -> None:  # type: ignore[no-untyped-def]
    port = free_port()
    mcu = FakeMcu(mocap_to=("127.0.0.1", port)).start()
    try:
        # staleness limits far above a loaded machine's stalls (one run saw the tip 122 ms
        # old): this test is about the wiring, the limits are tested in test_hardware.py
        server = live_server_factory(
            robot="hardware",
            serial_url=mcu.port,
            mocap_udp=f"127.0.0.1:{port}",
            tip_stale_ms=5000.0,
            telemetry_stale_ms=5000.0,
        )
        health = httpx.get(f"{server.url}/api/health").json()
        robot = health["robot"]
        assert robot["backend"] == "hardware" and robot["healthy"] is True, robot
        assert robot["stats"]["telemetry"] > 0 and robot["fault"] is None
        server.stop()  # closes the port and the UDP listener
    finally:
        mcu.stop()
