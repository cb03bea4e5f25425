"""The reference client's clock offset (NTP-style, best of recent pings) and the one-way
delays it gives: exact on synthetic samples, bounded on a real server (whose clock is this
machine's: the true offset is 0), and the injected delay seen on each way apart."""

from __future__ import annotations

import httpx
import pytest

from app.client import ClockSync, ConsoleClient


def test_the_shortest_round_trip_gives_the_offset() -> None:
    c = ClockSync(window=4)
    assert c.offset_s is None and c.downlink_s(server_t=1.0, received=1.0) is None
    # the server's clock is 100 s ahead; the first trip queued 40 ms on the way there only
    c.add(sent=0.0, server_t=100.05, received=0.06)
    c.add(sent=1.0, server_t=101.005, received=1.01)  # 5 ms each way: the best sample
    c.add(sent=2.0, server_t=102.005, received=2.03)  # 25 ms back
    assert c.offset_s == pytest.approx(100.0) and c.error_bound_s == pytest.approx(0.005)
    assert c.uplink_s(sent=3.0, server_t=103.2) == pytest.approx(0.2)
    assert c.downlink_s(server_t=103.2, received=3.5) == pytest.approx(0.3)
    for k in range(4):  # the window moves on: the old best sample is forgotten
        c.add(sent=10.0 + k, server_t=110.0 + k + 0.01, received=10.0 + k + 0.04)
    assert c.offset_s == pytest.approx(99.99)
    c.add(sent=5.0, server_t=0.0, received=4.0)  # a reply to no ping of ours: ignored
    assert len(c.samples) == 4


async def test_one_way_delays_over_an_injected_link(live_server) -> None:  # type: ignore[no-untyped-def]
    ex = {"Authorization": f"Bearer {live_server.experimenter_token}"}
    spec = {"command_delay_ms": 120, "state_delay_ms": 60}
    async with httpx.AsyncClient() as http:
        r = await http.put(f"{live_server.url}/api/network", headers=ex, json=spec)
        assert r.status_code == 200
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        offset = await c.sync_clock()
        bound = c.clock.error_bound_s
        assert bound is not None and abs(offset) <= bound  # one clock: the truth is 0
        for _ in range(400):  # pings are not delayed; commands and states are
            await c.command((0.0, 0.0, 0.01), device="keyboard")
            await c.recv_type("state", timeout=30)
            if c.uplink_s is not None:
                break
        assert c.uplink_s is not None and c.downlink_s is not None
        # no frame can beat the injected delay; the offset's error is all that can shave it
        assert c.uplink_s >= 0.120 - bound
        assert c.downlink_s >= 0.060 - bound


async def test_a_new_connection_is_acknowledged_from_its_own_first_seq(live_server) -> None:  # type: ignore[no-untyped-def]
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        for _ in range(30):
            seq = await c.command((0.0, 0.0, 0.01), device="keyboard")
        await c.wait_state(lambda m: m["seq_ack"] == seq, timeout=30)
    async with ConsoleClient(live_server.url, live_server.operator_token) as c:
        await c.sync_clock(pings=2, timeout=30)
        first = await c.command((0.0, 0.0, 0.01), device="keyboard")
        s = await c.wait_state(lambda m: m["seq_ack"] is not None, timeout=30)
        assert s["seq_ack"] == first == 1  # not the last connection's 30
        assert c.uplink_s is not None
