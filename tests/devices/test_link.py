"""The line protocol: round trips, corruption always detected, range checks, line splitting."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.devices import link
from app.devices.link import (
    Command,
    EStop,
    LineBuffer,
    LinkError,
    McuError,
    Release,
    Stop,
    Telemetry,
)

seqs = st.integers(min_value=0, max_value=link.SEQ_MOD - 1)


def _f(limit: float) -> st.SearchStrategy[float]:
    return st.floats(min_value=-limit, max_value=limit, allow_nan=False, allow_infinity=False)


commands = st.builds(
    Command,
    seqs,
    _f(link.MOTOR_MAX_RAD_S),
    _f(link.MOTOR_MAX_RAD_S),
    _f(link.MOTOR_MAX_RAD_S),
    _f(link.REEL_MAX_M_S),
    st.booleans(),
)
telemetry = st.builds(
    Telemetry,
    seqs,
    st.integers(min_value=0, max_value=link.T_MS_MOD - 1),
    st.tuples(_f(link.ANGLE_MAX_RAD), _f(link.ANGLE_MAX_RAD), _f(link.ANGLE_MAX_RAD)),
    _f(link.REEL_LENGTH_MAX_M),
    _f(link.PRESSURE_MAX_PA),
)
errors = st.builds(
    McuError,
    st.integers(min_value=0, max_value=999),
    st.text(
        alphabet=st.characters(min_codepoint=32, max_codepoint=126, exclude_characters="*"),
        max_size=link.ERROR_TEXT_MAX,
    ),
)
seq_only = st.one_of(st.builds(Stop, seqs), st.builds(EStop, seqs), st.builds(Release, seqs))
messages = st.one_of(commands, telemetry, seq_only, errors)


def _close(a: float, b: float, tol: float) -> bool:
    return abs(a - b) <= tol


def test_crc_check_value() -> None:
    # the standard check value of CRC-16/CCITT-FALSE: a firmware port can test itself on it
    assert link.crc16(b"123456789") == 0x29B1


def test_a_known_line() -> None:
    line = link.encode(Command(7, 0.25, 0.0, -1.5, 0.02, True))
    assert line == b"C 7 0.2500 0.0000 -1.5000 0.02000 1 *%04X\n" % link.crc16(
        b"C 7 0.2500 0.0000 -1.5000 0.02000 1 "
    )


@given(commands)
def test_command_round_trip(msg: Command) -> None:
    line = link.encode(msg)
    assert line.endswith(b"\n") and len(line) - 1 <= link.MAX_LINE
    back = link.decode(line)
    assert isinstance(back, Command)
    assert (back.seq, back.gripper) == (msg.seq, msg.gripper)
    for a, b in ((back.s1, msg.s1), (back.s2, msg.s2), (back.s3, msg.s3)):
        assert _close(a, b, 0.5e-4 + 1e-12)
    assert _close(back.reel, msg.reel, 0.5e-5 + 1e-12)


@given(telemetry)
def test_telemetry_round_trip(msg: Telemetry) -> None:
    back = link.decode(link.encode(msg))
    assert isinstance(back, Telemetry)
    assert (back.seq, back.t_ms) == (msg.seq, msg.t_ms)
    for a, b in zip(back.q, msg.q, strict=True):
        assert _close(a, b, 0.5e-5 + 1e-9)
    assert _close(back.reel_m, msg.reel_m, 0.5e-5 + 1e-12)
    assert _close(back.pressure_pa, msg.pressure_pa, 0.5 + 1e-9)


@given(st.one_of(seq_only, errors))
def test_stop_estop_release_and_error_round_trip_exactly(
    msg: Stop | EStop | Release | McuError,
) -> None:
    assert link.decode(link.encode(msg)) == msg


def test_the_emergency_stop_lines() -> None:
    """docs/hardware.md's examples: X raises, R releases, sealed like every other line."""
    assert link.encode(EStop(7)) == b"X 7 *%04X\n" % link.crc16(b"X 7 ")
    assert link.encode(Release(8)).startswith(b"R 8 *")
    assert link.decode(link.encode(EStop(65535))) == EStop(65535)


def test_carriage_return_is_accepted() -> None:
    line = link.encode(Stop(3))
    assert link.decode(line[:-1] + b"\r\n") == Stop(3)


@given(messages, st.data())
@settings(max_examples=400)
def test_any_changed_byte_is_detected(msg: link.Message, data: st.DataObject) -> None:
    line = link.encode(msg)[:-1]
    i = data.draw(st.integers(min_value=0, max_value=len(line) - 1), label="position")
    b = data.draw(st.integers(min_value=0, max_value=255).filter(lambda b: b != line[i]))
    bad = line[:i] + bytes([b]) + line[i + 1 :]
    if b == ord("\n"):
        bad = bad[: bad.index(b"\n")]  # the receiver sees the line cut there
    with pytest.raises(LinkError):
        link.decode(bad)


@given(messages, st.data())
@settings(max_examples=400)
def test_any_flipped_bits_are_detected(msg: link.Message, data: st.DataObject) -> None:
    line = bytearray(link.encode(msg)[:-1])
    i = data.draw(st.integers(min_value=0, max_value=len(line) - 2), label="position")
    mask = data.draw(st.integers(min_value=1, max_value=0xFFFF), label="mask")
    line[i] ^= mask & 0xFF
    line[i + 1] ^= mask >> 8
    if b"\n" in line:
        line = line[: line.index(b"\n")]
    with pytest.raises(LinkError):
        link.decode(bytes(line))


@given(messages, st.data())
def test_truncated_or_doubled_lines_are_detected(msg: link.Message, data: st.DataObject) -> None:
    line = link.encode(msg)[:-1]
    n = data.draw(st.integers(min_value=0, max_value=len(line) - 1))
    with pytest.raises(LinkError):
        link.decode(line[:n])
    with pytest.raises(LinkError):
        link.decode(line + line)


@pytest.mark.parametrize(
    ("msg", "field"),
    [
        (Command(0, math.nan, 0.0, 0.0, 0.0, False), "s1"),
        (Command(0, 0.0, math.inf, 0.0, 0.0, False), "s2"),
        (Command(0, 0.0, 0.0, -25.0, 0.0, False), "s3"),
        (Command(0, 0.0, 0.0, 0.0, 2.0, False), "reel"),
        (Command(70000, 0.0, 0.0, 0.0, 0.0, False), "seq"),
        (Stop(-1), "seq"),
        (EStop(70000), "seq"),
        (Telemetry(0, 0, (0.0, math.nan, 0.0), 0.4, 1e4), "q2"),
        (Telemetry(0, 0, (0.0, 0.0, 0.0), 11.0, 1e4), "reel_m"),
        (Telemetry(0, 0, (0.0, 0.0, 0.0), 0.4, math.inf), "pressure_pa"),
        (Telemetry(0, -5, (0.0, 0.0, 0.0), 0.4, 1e4), "t_ms"),
        (McuError(1, "no * allowed"), "error text"),
        (McuError(1000, "x"), "error code"),
    ],
)
def test_encode_rejects_bad_values_naming_the_field(msg: link.Message, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        link.encode(msg)


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"C 1 0.1 0.2 0.3 0.0 2", "gripper"),
        (b"C 1 0.1 0.2 0.3 0.0", "fields"),
        (b"C 1 nan 0.2 0.3 0.0 1", "s1"),
        (b"C 1 99.0 0.2 0.3 0.0 1", "outside"),
        (b"T 1 2 0.1 0.2 0.3 0.4 1e4", "pressure_pa"),
        (b"Q 1", "unknown line kind"),
        (b"X 1 2", "fields"),
        (b"R", "fields"),
        (b"S 01", "seq"),
    ],
)
def test_well_sealed_but_invalid_lines_say_why(payload: bytes, reason: str) -> None:
    sealed = payload + b" *%04X" % link.crc16(payload + b" ")
    with pytest.raises(LinkError, match=reason):
        link.decode(sealed)


def test_seq_gap_wraps() -> None:
    assert link.seq_gap(4, 5) == 0
    assert link.seq_gap(4, 7) == 2
    assert link.seq_gap(65535, 0) == 0
    assert link.seq_gap(65534, 1) == 2


@given(st.lists(messages, min_size=1, max_size=8), st.lists(st.integers(0, 400), max_size=6))
def test_line_buffer_reassembles_lines_split_anywhere(
    msgs: list[link.Message], cuts: list[int]
) -> None:
    stream = b"".join(link.encode(m) for m in msgs)
    points = sorted({min(c, len(stream)) for c in cuts})
    buf = LineBuffer()
    lines: list[bytes] = []
    prev = 0
    for c in [*points, len(stream)]:
        lines += buf.feed(stream[prev:c])
        prev = c
    assert [link.decode(x) for x in lines] == [link.decode(link.encode(m)) for m in msgs]
    assert buf.overlong == 0


def test_line_buffer_drops_overlong_garbage_and_recovers() -> None:
    buf = LineBuffer()
    good = link.encode(Stop(9))
    out = buf.feed(b"x" * 300)  # no newline yet: dropped, not kept growing
    out += buf.feed(b"y" * 300 + b"\n" + good)
    out += buf.feed(b"z" * (link.MAX_LINE + 10) + b"\n" + good)
    assert out == [good[:-1], good[:-1]]
    assert buf.overlong == 2
