"""The WebSocket protocol, version 1: every client frame is validated here, in one place.

:func:`parse` turns one text frame into a message model or a :class:`ProtocolError` whose
``code`` and ``message`` go back to the client in an ``error`` frame; nothing a client sends can
raise anything else. The server's frames (``welcome``, ``state``, ``pong``, ``error``) are built
by the ``*_frame`` helpers; ``state`` is built from the tick's recorded
:class:`~app.episode.samples.Sample`, a :class:`TickShown` and a :class:`LiveStatus`, so a
field the frame shares with the recording has one source. The full description, with examples,
is docs/protocol.md.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictInt, ValidationError

from app.control.haptics import NO_LAW, ForceLaw, law_dict
from app.control.mapping import DEFAULT_MAPPINGS, DeviceMapping
from app.control.paradigms import PRESETS, Paradigm, ParadigmError, guidance_modes
from app.control.paradigms import blended as blended_paradigm
from app.control.paradigms import preset as preset_paradigm
from app.control.tick import ControllerState, TickOutput
from app.core.messages import Device, Mode
from app.core.vectors import Vec3
from app.episode.samples import Sample
from app.live.estop import REASON_MAX

PROTOCOL_VERSION = 1

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3In = tuple[Finite, Finite, Finite]

# close codes (4000-4999 are the application's)
CLOSE_UNAUTHORIZED = 4401
CLOSE_FORBIDDEN = 4403
CLOSE_BUSY = 4409
CLOSE_INVALID = 4422  # a query parameter out of its range (app.api.ws_query)
CLOSE_RATE_LIMITED = 4429  # an observer whose token's observers sent too many frames


class ProtocolError(Exception):
    """A client frame the server ignored: sent back as ``{"type": "error", code, message}``."""

    def __init__(self, code: str, message: str, *, seq: int | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.seq = seq


class _Msg(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class Buttons(_Msg):
    """Levels, not events: both are sent with every command that carries buttons."""

    gripper: StrictBool = False  # true while the gripper attracts; false inflates and releases
    grasped: StrictBool = False  # true while the operator asserts that an item is held


class DeviceLink(_Msg):
    """What a device bridge reports of its own side: the rate its device loop achieves and
    the age of the state it renders from (optional; the console shows and records them)."""

    device_hz: Finite = Field(ge=0.0, le=100_000.0)
    state_age_ms: Finite = Field(ge=0.0, le=600_000.0)


class Command(_Msg):
    type: Literal["command"]
    seq: StrictInt = Field(ge=0)
    t: Finite = 0.0
    device: Device
    mode: Mode
    vector: Vec3In
    buttons: Buttons | None = None
    link: DeviceLink | None = None


class SetParadigm(_Msg):
    type: Literal["set_paradigm"]
    paradigm: str | None = None
    alpha: Vec3In | None = None
    guidance: str | None = Field(default=None, max_length=64)  # a registered law


class Ping(_Msg):
    type: Literal["ping"]
    t: Finite


class EStopMsg(_Msg):
    """Raise the emergency stop (the operator socket only; only the experimenter clears it)."""

    type: Literal["estop"]
    reason: str | None = Field(default=None, max_length=REASON_MAX)


ClientMessage = Command | SetParadigm | Ping | EStopMsg
_MODELS: dict[str, type[_Msg]] = {
    "command": Command,
    "set_paradigm": SetParadigm,
    "ping": Ping,
    "estop": EStopMsg,
}


def _describe(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors()[:3]:
        where = ".".join(str(p) for p in err["loc"]) or "frame"
        parts.append(f"{where}: {err['msg']}")
    return "; ".join(parts)


def parse(
    text: str | bytes,
    *,
    max_bytes: int = 4096,
    mappings: dict[Device, DeviceMapping] | None = None,
) -> ClientMessage:
    """One client frame to a message; :class:`ProtocolError` for anything else."""
    if isinstance(text, bytes):
        raise ProtocolError("bad_frame", "send JSON text frames, not binary")
    if len(text) > max_bytes:
        raise ProtocolError("too_large", f"frame of {len(text)} bytes; the limit is {max_bytes}")
    try:
        obj: Any = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ProtocolError("bad_json", f"not valid JSON: {str(exc)[:80]}") from None
    if not isinstance(obj, dict):
        raise ProtocolError("bad_json", "a frame must be a JSON object with a 'type'")
    kind = obj.get("type")
    model = _MODELS.get(kind) if isinstance(kind, str) else None
    if model is None:
        raise ProtocolError(
            "unknown_type", f"unknown type {kind!r}; clients send {', '.join(_MODELS)}"
        )
    seq = obj.get("seq") if isinstance(obj.get("seq"), int) else None
    try:
        msg = model.model_validate_json(text)
    except ValidationError as exc:
        finite = any(e["type"] == "finite_number" for e in exc.errors())
        raise ProtocolError(
            "not_finite" if finite else "invalid", _describe(exc), seq=seq
        ) from None
    if isinstance(msg, Command):
        m = (mappings or DEFAULT_MAPPINGS)[msg.device]
        worst = max(abs(v) for v in msg.vector)
        if worst > m.max_abs:
            raise ProtocolError(
                "out_of_range",
                f"vector component {worst:g} beyond the {msg.device}'s range ±{m.max_abs:g}",
                seq=msg.seq,
            )
    if isinstance(msg, SetParadigm):
        resolve_paradigm(msg)  # unknown slug or bad alpha: an error now, not in the loop
    return msg  # type: ignore[return-value]


def resolve_paradigm(msg: SetParadigm) -> Paradigm:
    """A ``set_paradigm`` frame (a preset slug, or alpha plus guidance) to a paradigm."""
    try:
        if msg.paradigm is not None:
            if msg.alpha is not None:
                raise ProtocolError("invalid", "give either paradigm or alpha, not both")
            p = preset_paradigm(msg.paradigm)
            return p if msg.guidance is None else blended_paradigm(p.alpha, msg.guidance)
        if msg.alpha is None:
            raise ProtocolError("invalid", "set_paradigm needs paradigm (a slug) or alpha")
        return blended_paradigm(list(msg.alpha), msg.guidance or "none")
    except ParadigmError as exc:
        raise ProtocolError("unknown_paradigm", str(exc)) from None


class TokenBucket:
    """Flood guard: ``rate`` messages per second sustained, ``burst`` at once."""

    def __init__(self, *, rate: float, burst: int, clock: Any = time.monotonic) -> None:
        self.rate = rate
        self.burst = float(burst)
        self.tokens = float(burst)
        self.clock = clock
        self.last = clock()

    def take(self) -> bool:
        now = self.clock()
        self.tokens = min(self.burst, self.tokens + (now - self.last) * self.rate)
        self.last = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


# server -> client frames ----------------------------------------------------------------


def error_frame(code: str, message: str, *, seq: int | None = None) -> str:
    body: dict[str, object] = {"type": "error", "code": code, "message": message}
    if seq is not None:
        body["seq"] = seq
    return json.dumps(body)


def pong_frame(t: float, *, server_t: float) -> str:
    return json.dumps({"type": "pong", "t": t, "server_t": server_t})


def resetting_frame() -> str:
    """A reset has begun: the loop's state stands still until it ends (the hardware returns to
    its start pose first, for seconds), and clients say so instead of "no state"."""
    return json.dumps({"type": "resetting"})


def reset_frame(*, scene_version: int) -> str:
    """Between trials: the operator's client turns its toggles back off."""
    return json.dumps({"type": "reset", "scene_version": scene_version})


def paradigm_dict(p: Paradigm) -> dict[str, object]:
    return {"name": p.name, "alpha": list(p.alpha), "guidance": p.guidance}


def mapping_dict(m: DeviceMapping) -> dict[str, object]:
    return {
        "axes": list(m.axes),
        "signs": list(m.signs),
        "deadzone": m.deadzone,
        "position_scale": m.position_scale,
        "rate_gain": m.rate_gain,
        "max_abs": m.max_abs,
        "f_max": m.f_max,
    }


def welcome_frame(
    *,
    role: str,
    access: str,
    rate_hz: float,
    state_hz: float,
    watchdog_ms: float,
    scene: dict[str, object],
    mappings: dict[Device, DeviceMapping],
    can_set_paradigm: bool,
    viser_port: int | None,
    max_frame_bytes: int,
    view_path: str | None = None,
    max_msgs_per_s: float,
    paradigm: Paradigm,
    resetting: bool = False,
) -> str:
    return json.dumps(
        {
            "type": "welcome",
            "protocol": PROTOCOL_VERSION,
            "role": role,
            "access": access,
            "rate_hz": rate_hz,
            "state_hz": state_hz,
            "watchdog_ms": watchdog_ms,
            "scene": scene,
            "mappings": {d: mapping_dict(m) for d, m in mappings.items()},
            "paradigms": {slug: paradigm_dict(p) for slug, p in PRESETS.items()},
            "guidance_modes": list(guidance_modes()),
            "paradigm": paradigm_dict(paradigm),
            "can_set_paradigm": can_set_paradigm,
            "viser_port": viser_port,  # viser's own, on loopback: open view_path instead
            "view_path": view_path,
            "limits": {"max_frame_bytes": max_frame_bytes, "max_msgs_per_s": max_msgs_per_s},
            "resetting": resetting,  # a reset is under way (see the resetting frame)
        }
    )


@dataclass(frozen=True, slots=True)
class TickShown:
    """What the ``state`` frame shows of a tick beyond its recorded :class:`Sample`: the
    controller's count and clock after it (``t_end``: the sample's ``t`` is when the tick
    began), the paradigm's target, and what the tick computed without recording it."""

    tick: int
    t_end: float
    alpha_target: Vec3
    guidance: str
    distance: float  # |goal - tip| (m), as the tick measured it
    force_device: Vec3  # the guidance force in the device frame, saturated
    law: ForceLaw = NO_LAW  # the law behind the force, for a bridge to render

    @classmethod
    def of(cls, state: ControllerState, out: TickOutput, law: ForceLaw) -> TickShown:
        """``state`` and ``out`` as the tick left them."""
        par = state.paradigm
        return cls(
            tick=state.tick,
            t_end=state.t,
            alpha_target=par.alpha,
            guidance=par.guidance,
            distance=out.distance,
            force_device=out.force_device,
            law=law,
        )


@dataclass(frozen=True, slots=True)
class LiveStatus:
    """The live system around a tick: the operator slot, the latches, the loop's timing."""

    server_t: float  # the server's monotonic clock at the tick (s)
    device: Device  # the name of the input device of the latest command
    seq_ack: int | None
    watchdog: bool
    estop: bool
    operator: bool  # an operator is connected
    done: bool
    scene_version: int
    rate_hz: float
    tick_ms: float
    missed: int
    operator_link: dict[str, float] | None = None  # the bridge's latest report, while fresh
    network: dict[str, float | bool] | None = None  # the injected channel, while it is on
    video: dict[str, object] | None = None  # the cameras' age and stale hold, with cameras


def state_frame(sample: Sample, shown: TickShown, live: LiveStatus) -> dict[str, object]:
    """The ``state`` frame of a tick (docs/protocol.md): its recorded sample, what else the
    tick computed, and the live status. A dict, not text: the hub serialises it once per tick
    for every client; its key order is the wire order. ``network`` is present only while
    injection is on, ``video`` only with cameras."""
    frame: dict[str, object] = {
        "type": "state",
        "protocol": PROTOCOL_VERSION,
        "tick": shown.tick,
        "t": shown.t_end,
        "server_t": live.server_t,
        "paradigm": sample.paradigm,
        "alpha": list(sample.alpha),
        "alpha_target": list(shown.alpha_target),
        "guidance": shown.guidance,
        "phase": sample.phase,
        "item": sample.item,
        "tip": _finite3(sample.tip),
        "tip_true": _finite3(sample.tip_true),
        "desired": list(sample.desired),
        "command": list(sample.command),
        "goal": list(sample.goal),
        "distance": shown.distance,
        "force": list(sample.force),
        "force_device": list(shown.force_device),
        "law": law_dict(shown.law),
        "device": live.device,
        "stiffness": sample.stiffness,
        "holding": sample.holding,
        "items": [_finite3(p) for p in sample.items],
        "item_status": list(sample.item_status),
        "gripper": sample.gripper,
        "grasped": sample.grasped,
        "seq_ack": live.seq_ack,
        "watchdog": live.watchdog,
        "estop": live.estop,
        "operator": live.operator,
        "done": live.done,
        "scene_version": live.scene_version,
        "operator_link": live.operator_link,
        "loop": {
            "rate_hz": live.rate_hz,
            "lateness_ms": sample.lateness_ms,
            "tick_ms": live.tick_ms,
            "missed": live.missed,
        },
    }
    if live.network is not None:
        frame["network"] = live.network
    if live.video is not None:
        frame["video"] = live.video
    return frame


def _finite3(p: Vec3) -> list[float | None]:
    """JSON has no NaN: an unmeasured coordinate (hardware has no truth) goes out as null."""
    return [x if math.isfinite(x) else None for x in p]


def finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None
