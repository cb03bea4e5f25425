"""Parameter paths: every settable field of a run, by its dotted path, and setting them.

A path reaches any field of ``ControlConfig`` (``gains.epsilon``; a guidance law's parameters under
its key, without the ``laws.``: ``aan.k_max``, ``corridor.k``), of ``SimParams``
under ``sim.`` (``sim.tracker.noise_m``), the run's own ``rate_hz`` and ``max_time_s``, the channel
under ``network.`` (app/sim/network.py) and a simulated device port under ``port.``
(app/episode/port.py). ``sgm serve --param``, ``sgm simulate --param`` and study files all set
parameters through :func:`apply`, so a mistake gets the same message everywhere. A simulated
operator's profile fields are paths under ``operator.`` (``operator.depth_compression``) for
``sgm simulate`` and study files, set on the run's profile by :func:`split_operator`: a live
server has no simulated operator.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from typing import Any

from app.control.tick import ControlConfig
from app.episode.port import BRIDGE_BUDGET, PortSpec
from app.operators.human import PROFILES, OperatorProfile
from app.operators.profiles import ProfileError, with_fields
from app.sim.network import ChannelError, NetworkSpec
from app.sim.world import SimParams

Value = float | int | bool | str
RUN_FIELDS: dict[str, Value] = {"rate_hz": 100.0, "max_time_s": 300.0}
# the channel of a headless run (study files only: ``--param`` on serve/simulate does not take
# them, those commands have --delay-ms). ``delay_ms`` sets both directions; a one-way path given
# with it overrides its direction.
NETWORK_FIELDS: dict[str, Value] = {
    "network.delay_ms": 0.0,
    "network.command_delay_ms": 0.0,
    "network.state_delay_ms": 0.0,
    "network.jitter_ms": 0.0,
    "network.loss": 0.0,
}
# the device port of a headless run (study files only); giving any of them gives the run one, so
# a run without them is the static compliant hand it always was (and keeps its cache key)
PORT_FIELDS: dict[str, Value] = {
    "port.passivity": True,
    "port.budget_j": BRIDGE_BUDGET,
    "port.rate_hz": 1000.0,
}


OPERATOR = "operator."  # a simulated operator's profile fields (sgm simulate, study files)


class ParameterError(ValueError):
    """A parameter path or value that cannot be set; the message names the path."""


LAWS = "laws"  # ControlConfig's field of the guidance laws' parameters: its paths start at the key


def _walk(obj: object, prefix: str) -> Iterator[tuple[str, Value]]:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            inner = "" if isinstance(obj, ControlConfig) and f.name == LAWS else f"{f.name}."
            yield from _walk(getattr(obj, f.name), f"{prefix}{inner}")
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from _walk(v, f"{prefix}{k}.")
    elif isinstance(obj, bool | int | float | str):
        yield prefix[:-1], obj


def parameter_paths() -> dict[str, Value]:
    """Every settable parameter path and its default (tuples and the scene are not factors)."""
    paths: dict[str, Value] = dict(RUN_FIELDS)
    config = ControlConfig()
    clash = set(config.laws) & {f.name for f in dataclasses.fields(config)}
    if clash:  # (a lab's law whose key is a field of the configuration)
        raise ParameterError(
            f"guidance law key(s) {sorted(clash)} clash with ControlConfig's fields"
        )
    paths.update(_walk(config, ""))
    paths.update(_walk(SimParams(), "sim."))
    return paths


def operator_paths(profile: OperatorProfile | None = None) -> dict[str, Value]:
    """A profile's numeric fields as paths, with their values in ``profile`` (default: the
    built-in naive person)."""
    base = profile or PROFILES["naive"]
    fields = (f.name for f in dataclasses.fields(OperatorProfile) if f.name != "name")
    return {f"{OPERATOR}{name}": getattr(base, name) for name in fields}


def split_operator(
    overrides: dict[str, Value], profile: OperatorProfile
) -> tuple[dict[str, Value], OperatorProfile]:
    """``overrides`` without the ``operator.*`` paths (for :func:`apply`), and ``profile`` with
    them set, each checked against its field's range (app/operators/profiles.py)."""
    given = {k: v for k, v in overrides.items() if k.startswith(OPERATOR)}
    if not given:
        return overrides, profile
    rest = {k: v for k, v in overrides.items() if k not in given}
    valid = operator_paths()
    for path in given:
        if path not in valid:
            raise ParameterError(unknown_path(path, valid))
    try:
        changed = with_fields(
            profile, {k[len(OPERATOR) :]: v for k, v in given.items()}, prefix=OPERATOR
        )
    except ProfileError as exc:
        raise ParameterError(str(exc)) from None
    return rest, changed


def study_paths() -> dict[str, Value]:
    """What a study file may set: :func:`parameter_paths`, the channel's, the port's and the
    simulated operator's paths."""
    return {**parameter_paths(), **NETWORK_FIELDS, **PORT_FIELDS, **operator_paths()}


def port_spec(overrides: dict[str, Value]) -> PortSpec | None:
    """The device port the ``port.*`` paths of ``overrides`` describe (None: none given)."""
    given = {k: v for k, v in overrides.items() if k in PORT_FIELDS}
    if not given:
        return None
    try:
        return PortSpec(
            passivity=bool(given.get("port.passivity", True)),
            budget_j=float(given.get("port.budget_j", BRIDGE_BUDGET)),
            rate_hz=float(given.get("port.rate_hz", 1000.0)),
        )
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


def split_port(overrides: dict[str, Value]) -> tuple[dict[str, Value], PortSpec | None]:
    """``overrides`` without the ``port.*`` paths (for :func:`apply`), and their port."""
    rest = {k: v for k, v in overrides.items() if k not in PORT_FIELDS}
    return rest, port_spec(overrides)


def network_spec(overrides: dict[str, Value]) -> NetworkSpec | None:
    """The channel the ``network.*`` paths of ``overrides`` describe (None: none given).

    A value out of range is a :class:`ParameterError` naming its path.
    """
    given = {k: float(v) for k, v in overrides.items() if k in NETWORK_FIELDS}
    if not given:
        return None
    both = given.get("network.delay_ms", 0.0)
    fields = {
        "command_delay_ms": given.get("network.command_delay_ms", both),
        "state_delay_ms": given.get("network.state_delay_ms", both),
        "jitter_ms": given.get("network.jitter_ms", 0.0),
        "loss": given.get("network.loss", 0.0),
    }
    try:
        return NetworkSpec(**fields)
    except ChannelError as exc:
        path = f"network.{exc.field}"
        if path not in given:  # the direction came from network.delay_ms
            path = "network.delay_ms"
        raise ParameterError(f"{path}: {str(exc).split(': ', 1)[1]}") from None


def split_network(
    overrides: dict[str, Value],
) -> tuple[dict[str, Value], NetworkSpec | None]:
    """``overrides`` without the ``network.*`` paths (for :func:`apply`), and their channel."""
    rest = {k: v for k, v in overrides.items() if k not in NETWORK_FIELDS}
    return rest, network_spec(overrides)


def _check_study_value(path: str, value: Value, default: Value) -> Value:
    """:func:`_check_value`, and the ranges a run needs: ``rate_hz`` and ``max_time_s`` > 0, a
    channel's delay and jitter >= 0 and at most 10 s, its loss in [0, 1), a port's figures."""
    value = _check_value(path, value, default)
    if path in RUN_FIELDS and not (math.isfinite(float(value)) and float(value) > 0):
        raise ValueError(f"{path}: must be a finite number > 0, got {value}")
    if path in NETWORK_FIELDS:
        try:
            network_spec({path: value})
        except ParameterError as exc:
            raise ValueError(str(exc)) from None
    if path in PORT_FIELDS:
        try:
            port_spec({path: value})
        except ParameterError as exc:
            raise ValueError(str(exc)) from None
    if path.startswith(OPERATOR):
        try:
            split_operator({path: value}, PROFILES["naive"])
        except ParameterError as exc:
            raise ValueError(str(exc)) from None
    if path.split(".")[0] in ControlConfig().laws:  # a law's own check (corridor.k >= 0)
        try:
            apply(ControlConfig(), SimParams(), {path: value})
        except ParameterError as exc:
            raise ValueError(str(exc)) from None
    return value


def _set(obj: Any, parts: list[str], value: Value) -> Any:
    head, rest = parts[0], parts[1:]
    if isinstance(obj, dict):
        new = dict(obj)
        new[head] = _set(obj[head], rest, value) if rest else value
        return new
    child = _set(getattr(obj, head), rest, value) if rest else value
    return dataclasses.replace(obj, **{head: child})


def apply(
    config: ControlConfig, sim: SimParams, overrides: dict[str, Value]
) -> tuple[ControlConfig, SimParams, dict[str, Value]]:
    """The configuration with ``overrides`` set (dataclasses.replace down each path).

    Returns the control config, the simulator parameters and the run fields (rate, max time).
    """
    valid = parameter_paths()
    run = dict(RUN_FIELDS)
    for path, value in overrides.items():
        if path.startswith(OPERATOR):  # (split_operator takes them off where there is one)
            raise ParameterError(
                f"{path}: a simulated operator's field, set by sgm simulate and study files; "
                "here the operator is a person"
            )
        if path not in valid:
            raise ParameterError(unknown_path(path, valid))
        try:  # "aan.k_max=abc" is refused here, not as a TypeError deep inside a trial
            value = _check_value(path, value, valid[path])
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        if path in RUN_FIELDS:
            run[path] = value
        elif path.startswith("sim."):
            sim = _set(sim, path.split(".")[1:], value)
        else:
            parts = path.split(".")
            if parts[0] in config.laws:
                parts = [LAWS, *parts]
            try:  # a law's parameters may refuse a value (corridor.k < 0)
                config = _set(config, parts, value)
            except ValueError as exc:
                raise ParameterError(f"{path}: {exc}") from None
    return config, sim, run


def unknown_path(path: str, valid: dict[str, Value]) -> str:
    head = path.split(".")[0]
    near = [p for p in valid if p.split(".")[0] == head] or list(valid)
    return f"unknown parameter path {path!r}; valid paths: {', '.join(near)}"


def _check_value(path: str, value: Value, default: Value) -> Value:
    """Coerce ints to floats where the default is a float; reject other type mismatches."""
    if isinstance(default, bool) or isinstance(value, bool):
        if not (isinstance(default, bool) and isinstance(value, bool)):
            raise ValueError(f"{path}: expected {type(default).__name__}, got {value!r}")
        return value
    if isinstance(default, float) and isinstance(value, int):
        return float(value)
    if type(value) is not type(default):
        raise ValueError(f"{path}: expected {type(default).__name__}, got {value!r}")
    return value
