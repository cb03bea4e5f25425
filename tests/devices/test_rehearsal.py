"""A dress rehearsal of the hardware path: a pilot session through the console on
``robot=hardware``, against the fake microcontroller running the simulator's gripper and cubes
and streaming them as tracked markers. Grasps, the cubes' statuses and the done check then
behave as on the simulator, so a lab can rehearse a session before it connects its robot."""

from __future__ import annotations

import socket
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import httpx
import pytest

from app.core.scene import Scene
from app.devices.fake_mcu import FakeMcu
from app.devices.tracked import cube_status
from app.operators.profiles import load_profile
from app.pilot import run_pilot

if TYPE_CHECKING:
    from conftest import LiveServer, SceneFile


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_cube_under_an_attracting_tip_is_held_one_off_the_table_falls() -> None:
    scene = Scene()
    cube, table = scene.cube_size, scene.table_z
    rest = table - 0.5 * cube
    on_table = (0.1, 0.0, rest)
    tip_on_it = (0.1, 0.0, rest - 0.5 * cube)
    kw = {"cube": cube, "table_z": table, "capture_radius_m": 0.02}
    assert cube_status([on_table], tip_on_it, gripper_on=True, **kw) == (0, ("held",))
    assert cube_status([on_table], tip_on_it, gripper_on=False, **kw) == (None, ("table",))
    lifted = (0.1, 0.0, rest - 0.1)
    tip_on_lifted = (0.1, 0.0, rest - 0.1 - 0.5 * cube)
    # still on the magnet while it lets go (the release delay): held, though the level is off
    assert cube_status([lifted], tip_on_lifted, gripper_on=False, **kw) == (0, ("held",))
    assert cube_status([lifted], (0.0, 0.0, 0.5), gripper_on=False, **kw) == (None, ("falling",))


@pytest.mark.slow
async def test_a_pilot_session_completes_on_the_hardware_path(
    live_server_factory: Callable[..., LiveServer], compact_scene: SceneFile, tmp_path: Path
) -> None:
    udp = _free_udp_port()
    # the firmware's 250 ms watchdog is tested on its own (tests/devices/test_hardware.py); here,
    # beside the server, the pilot and the other test workers on two cores, a stall of the
    # command stream that long tripped it mid-carry once in a few runs and the trial ran out
    with FakeMcu(
        scene=compact_scene.scene,
        mocap_to=("127.0.0.1", udp),
        mocap_noise_m=0.0003,
        cubes=True,
        watchdog_s=5.0,
    ) as mcu:
        server = live_server_factory(
            scene_file=str(compact_scene.path),
            robot="hardware",
            serial_url=mcu.port,
            mocap_udp=f"127.0.0.1:{udp}",
        )
        out = await run_pilot(
            server.url,
            experimenter_token=server.experimenter_token,
            operator_token=server.operator_token,
            profile=load_profile("expert"),
            code="REHEARSAL",
            # (one trial: the grasp, the carry, the release and the done check are all in it,
            # and another costs 20 s of the suite on a 2-core machine)
            paradigms=["mostly-autonomous"],
            seed=3,
            max_time_s=90,
        )
        assert [t["status"] for t in out["trials"]] == ["completed"]
        # the cube the fake robot carried lies on its target, as the tracker saw it
        (placed,) = mcu.items()
        assert placed.status == "table"
        with httpx.Client(base_url=server.url, headers=server.experimenter_headers) as c:
            for t in out["trials"]:
                trial = c.get(f"/api/trials/{t['id']}").json()
                metrics = trial["metrics"]
                assert metrics["completed"] is True
                # placed where the tracked cube landed: within the scatter of a release
                assert metrics["placement_error_mean_mm"] < 40.0
                rows = c.get(f"/api/trials/{t['id']}/samples.csv").text.splitlines()
                header = rows[0].split(",")
                col = header.index("holding")
                # the tracker saw the cube held (the record counts items from 1) and let go
                assert {r.split(",")[col] for r in rows[1:]} == {"", "1"}
