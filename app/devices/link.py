"""The microcontroller line protocol: pure encode/decode of ASCII lines (docs/hardware.md).

Every line is ``<kind> <fields...> *<CRC>\\n``: the CRC-16/CCITT-FALSE of every byte before the
``*``, as four upper-case hex digits. A CRC-16 catches every burst error up to 16 bits and
every odd number of flipped bits, so a corrupted character can never pass as a good line; the
sequence numbers let each side count the lines it missed. Text, not binary, so that a lab can
watch the link with any serial terminal and write the firmware side with ``snprintf``.

PC -> MCU: ``C <seq> <s1> <s2> <s3> <reel> <gripper>`` (steering motor velocities rad/s, reel
velocity m/s of body growth, gripper 1 attract / 0 inflate to release), ``S <seq>`` (stop),
``X <seq>`` (emergency stop: latched, motion lines ignored) and ``R <seq>`` (release it).
MCU -> PC: ``T <seq> <t_ms> <q1> <q2> <q3> <reel_m> <pressure_pa>`` and ``E <code> <text>``.
"""

from __future__ import annotations

import binascii
import math
import re
from dataclasses import dataclass

from app.core.messages import MotorCommand
from app.core.vectors import Vec3

SEQ_MOD = 1 << 16  # sequence numbers count 0..65535 and wrap
T_MS_MOD = 1 << 32  # the MCU's millisecond clock wraps after 49.7 days
MAX_LINE = 120  # bytes before the newline; longer input is garbage
MOTOR_MAX_RAD_S = 20.0
REEL_MAX_M_S = 1.0
ANGLE_MAX_RAD = 1000.0
REEL_LENGTH_MAX_M = 10.0
PRESSURE_MAX_PA = 1.0e6  # gauge, either sign (sensor noise near zero is fine)
ERROR_TEXT_MAX = 80

# error codes the fake MCU uses; the firmware may add its own (docs/hardware.md)
ERR_CHECKSUM = 1
ERR_FORMAT = 2
ERR_RANGE = 3
ERR_WATCHDOG = 4
# acknowledgements of the emergency stop (not errors): the firmware sends one per X / R
ACK_ESTOP = 5
ACK_RELEASED = 6


class LinkError(ValueError):
    """A line that is not a valid protocol message; ``reason`` says what is wrong."""


@dataclass(frozen=True, slots=True)
class Command:
    """PC -> MCU: motor velocities and the gripper level, applied until the next line."""

    seq: int
    s1: float
    s2: float
    s3: float
    reel: float
    gripper: bool

    @staticmethod
    def of(seq: int, cmd: MotorCommand, *, gripper: bool) -> Command:
        return Command(seq, cmd.s1, cmd.s2, cmd.s3, cmd.reel, gripper)

    def motor(self) -> MotorCommand:
        return MotorCommand(self.s1, self.s2, self.s3, self.reel)


@dataclass(frozen=True, slots=True)
class Stop:
    """PC -> MCU: all motor velocities to zero now (the gripper keeps its level)."""

    seq: int


@dataclass(frozen=True, slots=True)
class EStop:
    """PC -> MCU: emergency stop. Motors stopped and braked, pressure held, gripper unchanged,
    every ``C`` ignored until :class:`Release` (the firmware answers ``E 5``)."""

    seq: int


@dataclass(frozen=True, slots=True)
class Release:
    """PC -> MCU: release the emergency stop; motors stay stopped until the next ``C``
    (the firmware answers ``E 6``)."""

    seq: int


@dataclass(frozen=True, slots=True)
class Telemetry:
    """MCU -> PC: motor angles, everted length and pressure at the MCU's clock ``t_ms``."""

    seq: int
    t_ms: int
    q: Vec3
    reel_m: float
    pressure_pa: float


@dataclass(frozen=True, slots=True)
class McuError:
    """MCU -> PC: something the firmware wants the operator to know (one line of text)."""

    code: int
    text: str


Message = Command | Stop | EStop | Release | Telemetry | McuError
Outgoing = Command | Stop | EStop | Release  # PC -> MCU: numbered by one counter


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection): check("123456789") 0x29B1.

    ``binascii.crc_hqx`` is exactly this CRC in C; docs/hardware.md has the firmware's loop.
    """
    return binascii.crc_hqx(data, 0xFFFF)


# ---- encode ---------------------------------------------------------------------------------
def _seq(name: str, v: int) -> str:
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < SEQ_MOD:
        raise ValueError(f"{name} must be an integer in [0, {SEQ_MOD - 1}], got {v!r}")
    return str(v)


def _num(name: str, v: float, limit: float, fmt: str) -> str:
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    if not -limit <= v <= limit:
        raise ValueError(f"{name} = {v!r} is outside [{-limit:g}, {limit:g}]")
    text = format(v, fmt)
    return "0" + text[2:] if text.startswith("-0") and float(text) == 0.0 else text


def _seal(payload: str) -> bytes:
    data = payload.encode("ascii") + b" "
    return data + b"*%04X\n" % crc16(data)


def encode(msg: Message) -> bytes:
    """One protocol line, newline included; ValueError names a NaN, inf or out-of-range field."""
    if isinstance(msg, Command):
        v = MOTOR_MAX_RAD_S
        return _seal(
            " ".join(
                (
                    "C",
                    _seq("seq", msg.seq),
                    _num("s1", msg.s1, v, ".4f"),
                    _num("s2", msg.s2, v, ".4f"),
                    _num("s3", msg.s3, v, ".4f"),
                    _num("reel", msg.reel, REEL_MAX_M_S, ".5f"),
                    "1" if msg.gripper else "0",
                )
            )
        )
    if isinstance(msg, Stop):
        return _seal(f"S {_seq('seq', msg.seq)}")
    if isinstance(msg, EStop):
        return _seal(f"X {_seq('seq', msg.seq)}")
    if isinstance(msg, Release):
        return _seal(f"R {_seq('seq', msg.seq)}")
    if isinstance(msg, Telemetry):
        if isinstance(msg.t_ms, bool) or not isinstance(msg.t_ms, int):
            raise ValueError(f"t_ms must be an integer, got {msg.t_ms!r}")
        if not 0 <= msg.t_ms < T_MS_MOD:
            raise ValueError(f"t_ms = {msg.t_ms} is outside [0, {T_MS_MOD - 1}]")
        a = ANGLE_MAX_RAD
        return _seal(
            " ".join(
                (
                    "T",
                    _seq("seq", msg.seq),
                    str(msg.t_ms),
                    _num("q1", msg.q[0], a, ".5f"),
                    _num("q2", msg.q[1], a, ".5f"),
                    _num("q3", msg.q[2], a, ".5f"),
                    _num("reel_m", msg.reel_m, REEL_LENGTH_MAX_M, ".5f"),
                    _num("pressure_pa", msg.pressure_pa, PRESSURE_MAX_PA, ".0f"),
                )
            )
        )
    if isinstance(msg, McuError):
        if not 0 <= msg.code <= 999:
            raise ValueError(f"error code must be in [0, 999], got {msg.code}")
        text = msg.text
        if len(text) > ERROR_TEXT_MAX or not _TEXT.fullmatch(text):
            raise ValueError(
                f"error text must be at most {ERROR_TEXT_MAX} printable ASCII characters "
                f"without '*', got {text!r}"
            )
        return _seal(f"E {msg.code} {text}")
    raise TypeError(f"not a protocol message: {msg!r}")


# ---- decode ---------------------------------------------------------------------------------
_TEXT = re.compile(r"[ -)+-~]*")  # printable ASCII except '*'
_LINE = re.compile(rb"([ -)+-~]*) \*([0-9A-F]{4})")
_INT = re.compile(r"0|[1-9][0-9]{0,9}")
_FLOAT = re.compile(r"-?[0-9]{1,7}(\.[0-9]{1,9})?")


def _int(name: str, text: str, mod: int) -> int:
    if not _INT.fullmatch(text) or int(text) >= mod:
        raise LinkError(f"{name}: expected an integer in [0, {mod - 1}], got {text!r}")
    return int(text)


def _float(name: str, text: str, limit: float) -> float:
    if not _FLOAT.fullmatch(text):
        raise LinkError(f"{name}: expected a decimal number, got {text!r}")
    v = float(text)
    if not -limit <= v <= limit:
        raise LinkError(f"{name} = {text} is outside [{-limit:g}, {limit:g}]")
    return v


def _fields(parts: list[str], n: int, kind: str) -> None:
    if len(parts) != n:
        raise LinkError(f"{kind} line: expected {n - 1} fields, got {len(parts) - 1}")


_SEQ_ONLY: dict[str, type[Stop | EStop | Release]] = {"S": Stop, "X": EStop, "R": Release}


def decode(line: bytes) -> Message:
    """Parse one line (without or with its ``\\n`` or ``\\r\\n``); LinkError says why not."""
    if line.endswith(b"\n"):
        line = line[:-1]
    if line.endswith(b"\r"):
        line = line[:-1]
    if len(line) > MAX_LINE:
        raise LinkError(f"line longer than {MAX_LINE} bytes")
    m = _LINE.fullmatch(line)
    if m is None:
        raise LinkError("not a protocol line (expected '<kind> <fields> *<CRC16 hex>')")
    payload = m.group(1)
    if crc16(payload + b" ") != int(m.group(2), 16):
        raise LinkError("checksum mismatch")
    text = payload.decode("ascii")
    kind = text[:2]
    if kind == "E ":
        code, _, message = text[2:].partition(" ")
        return McuError(_int("code", code, 1000), message)
    parts = text.split(" ")
    if parts[0] == "C":
        _fields(parts, 7, "C")
        if parts[6] not in ("0", "1"):
            raise LinkError(f"gripper: expected 0 or 1, got {parts[6]!r}")
        v = MOTOR_MAX_RAD_S
        return Command(
            _int("seq", parts[1], SEQ_MOD),
            _float("s1", parts[2], v),
            _float("s2", parts[3], v),
            _float("s3", parts[4], v),
            _float("reel", parts[5], REEL_MAX_M_S),
            parts[6] == "1",
        )
    if parts[0] in _SEQ_ONLY:
        _fields(parts, 2, parts[0])
        return _SEQ_ONLY[parts[0]](_int("seq", parts[1], SEQ_MOD))
    if parts[0] == "T":
        _fields(parts, 8, "T")
        a = ANGLE_MAX_RAD
        return Telemetry(
            _int("seq", parts[1], SEQ_MOD),
            _int("t_ms", parts[2], T_MS_MOD),
            (_float("q1", parts[3], a), _float("q2", parts[4], a), _float("q3", parts[5], a)),
            _float("reel_m", parts[6], REEL_LENGTH_MAX_M),
            _float("pressure_pa", parts[7], PRESSURE_MAX_PA),
        )
    raise LinkError(f"unknown line kind {parts[0]!r} (expected C, S, X, R, T or E)")


def seq_gap(previous: int, current: int) -> int:
    """Lines missed between two sequence numbers (modulo the wrap); 0 when consecutive."""
    return (current - previous - 1) % SEQ_MOD


class LineBuffer:
    """Splits a byte stream into lines; keeps a partial line for the next read.

    Bytes past :data:`MAX_LINE` without a newline are garbage (noise, a wrong baud rate): they
    are dropped up to the next newline and counted in ``overlong``.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._skipping = False
        self.overlong = 0

    def feed(self, data: bytes) -> list[bytes]:
        """The complete lines in ``data`` (without their ``\\n``) after what came before."""
        out: list[bytes] = []
        buf = self._buf
        buf += data
        start = 0
        while True:
            end = buf.find(b"\n", start)
            if end < 0:
                break
            if self._skipping:
                self._skipping = False
            elif end - start <= MAX_LINE + 1:  # allow the '\r' of '\r\n'
                out.append(bytes(buf[start:end]))
            else:
                self.overlong += 1
            start = end + 1
        del buf[:start]
        if len(buf) > MAX_LINE + 1:
            if not self._skipping:
                self.overlong += 1
            self._skipping = True
            buf.clear()
        return out
