"""The channel model on its own: seeded, deterministic, late but in order, and checked."""

from __future__ import annotations

import math

import pytest

from app.sim.network import Channel, ChannelError, Network, NetworkSpec, from_options


def _arrivals(seed: int, *, jitter_ms: float, loss: float) -> list[float | None]:
    ch: Channel[int] = Channel(delay_ms=50.0, jitter_ms=jitter_ms, loss=loss, seed=seed)
    return [ch.send(k * 0.01, k) for k in range(500)]


def test_a_fixed_delay_delivers_each_message_that_late() -> None:
    ch: Channel[str] = Channel(delay_ms=100.0, jitter_ms=0.0, loss=0.0, seed=1)
    assert ch.send(0.0, "a") == pytest.approx(0.1)
    assert ch.send(0.05, "b") == pytest.approx(0.15)
    assert ch.receive(0.099) == [] and ch.in_flight == 2
    assert [m for _, m in ch.receive(0.1)] == ["a"]
    assert [m for _, m in ch.receive(1.0)] == ["b"]
    assert (ch.sent, ch.lost, ch.delivered, ch.in_flight) == (2, 0, 2, 0)


def test_jitter_and_loss_are_seeded_and_keep_the_order() -> None:
    a = _arrivals(7, jitter_ms=30.0, loss=0.1)
    assert a == _arrivals(7, jitter_ms=30.0, loss=0.1)  # the same seed, the same deliveries
    assert a != _arrivals(8, jitter_ms=30.0, loss=0.1)
    got = [t for t in a if t is not None]
    assert got == sorted(got)  # late, never reordered (TCP)
    assert all(t >= k * 0.01 + 0.05 - 1e-12 for k, t in enumerate(a) if t is not None)
    lost = a.count(None)
    assert 20 < lost < 80  # about 10 % of 500, as this seed draws it


def test_clear_drops_what_is_on_the_way() -> None:
    net: Network[str, int] = Network(NetworkSpec.each_way(delay_ms=10.0), seed=0)
    net.commands.send(0.0, "x")
    assert net.commands.clear() == 1 and net.commands.receive(1.0) == []


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"command_delay_ms": -1.0}, "command_delay_ms"),
        ({"state_delay_ms": math.nan}, "state_delay_ms"),
        ({"jitter_ms": math.inf}, "jitter_ms"),
        ({"state_delay_ms": 1e6}, "state_delay_ms"),
        ({"loss": 1.0}, "loss"),
        ({"loss": -0.1}, "loss"),
    ],
)
def test_a_bad_value_names_its_field(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ChannelError) as exc:
        NetworkSpec(**kwargs)
    assert exc.value.field == field and str(exc.value).startswith(field)


def test_the_options_each_way() -> None:
    assert from_options(delay_ms=None) is None
    spec = from_options(delay_ms="80", jitter_ms="5", loss="0.02")
    assert spec == NetworkSpec(80.0, 80.0, 5.0, 0.02) and spec.active
    assert not NetworkSpec().active
    with pytest.raises(ChannelError, match=r"^--loss: "):
        from_options(delay_ms="0", loss="1")
    with pytest.raises(ChannelError, match=r"^--jitter-ms: expected a number"):
        from_options(delay_ms="0", jitter_ms="x")
