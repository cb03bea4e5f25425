"""The study file: which runs a study makes, over which parameters, analysed how.

A study file is TOML. It names the paradigms (presets or explicit per-axis alphas), the simulated
operators, the factors (a dotted parameter path and its levels), the repetitions, the metrics and
the analysis. Parameter paths reach any field of ``ControlConfig`` (``aan.k_max``,
``gains.epsilon``, ``mappings.haptic.f_max``), of ``SimParams`` under ``sim.``
(``sim.tracker.noise_m``), the run's own ``rate_hz`` and ``max_time_s``, and the channel between
operator and robot under ``network.`` (``network.delay_ms`` each way, ``network.jitter_ms``,
``network.loss``: app/sim/network.py), and a simulated haptic device at the operator's hand under
``port.`` (``port.passivity``, ``port.budget_j``, ``port.rate_hz``: app/study/port.py; any of
them gives the run a device port). pydantic validates the parsed file, so a mistake names its
field; an unknown path lists the valid ones.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from app.control.paradigms import GUIDANCE_MODES, SLUGS, Paradigm, ParadigmError, blended, preset
from app.control.tick import ControlConfig
from app.core.vectors import Vec3
from app.operators.human import PROFILES, OperatorProfile
from app.operators.profiles import load_profile
from app.sim.network import ChannelError, NetworkSpec
from app.sim.world import SimParams
from app.study.port import BRIDGE_BUDGET, PortSpec

Value = float | int | bool | str
METRICS: tuple[str, ...] = (
    "execution_time_s",
    "trajectory_length_m",
    "assistance_mean_n",
    "precision_m",
    "placement_error_mean_mm",
)
# what a device port measures (app/study/port.py): NaN for a run without one
PORT_METRICS: tuple[str, ...] = (
    "port_generated_j",
    "port_dissipated_j",
    "port_energy_j",
    "port_peak_force_n",
)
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
STUDIES_DIR = Path(__file__).resolve().parent.parent / "data" / "studies"


class StudyFileError(ValueError):
    """A study file that cannot be run; the message names the field."""


def _walk(obj: object, prefix: str) -> Iterator[tuple[str, Value]]:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            yield from _walk(getattr(obj, f.name), f"{prefix}{f.name}.")
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from _walk(v, f"{prefix}{k}.")
    elif isinstance(obj, bool | int | float | str):
        yield prefix[:-1], obj


def parameter_paths() -> dict[str, Value]:
    """Every settable parameter path and its default (tuples and the scene are not factors)."""
    paths: dict[str, Value] = dict(RUN_FIELDS)
    paths.update(_walk(ControlConfig(), ""))
    paths.update(_walk(SimParams(), "sim."))
    return paths


def study_paths() -> dict[str, Value]:
    """What a study file may set: :func:`parameter_paths`, the channel's and the port's paths."""
    return {**parameter_paths(), **NETWORK_FIELDS, **PORT_FIELDS}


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
        raise StudyFileError(str(exc)) from None


def split_port(overrides: dict[str, Value]) -> tuple[dict[str, Value], PortSpec | None]:
    """``overrides`` without the ``port.*`` paths (for :func:`apply`), and their port."""
    rest = {k: v for k, v in overrides.items() if k not in PORT_FIELDS}
    return rest, port_spec(overrides)


def network_spec(overrides: dict[str, Value]) -> NetworkSpec | None:
    """The channel the ``network.*`` paths of ``overrides`` describe (None: none given).

    A value out of range is a :class:`StudyFileError` naming its path.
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
        raise StudyFileError(f"{path}: {str(exc).split(': ', 1)[1]}") from None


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
        except StudyFileError as exc:
            raise ValueError(str(exc)) from None
    if path in PORT_FIELDS:
        try:
            port_spec({path: value})
        except StudyFileError as exc:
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
        if path not in valid:
            raise StudyFileError(unknown_path(path, valid))
        try:  # "aan.k_max=abc" is refused here, not as a TypeError deep inside a trial
            value = _check_value(path, value, valid[path])
        except ValueError as exc:
            raise StudyFileError(str(exc)) from None
        if path in RUN_FIELDS:
            run[path] = value
        elif path.startswith("sim."):
            sim = _set(sim, path.split(".")[1:], value)
        else:
            config = _set(config, path.split("."), value)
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


def _operator(value: str, info: ValidationInfo) -> str:
    """A built-in operator's name, or a profile file (relative to the study file's folder, or
    to the working folder for command-line options) checked and made absolute, so that the
    spec means the same file wherever it is re-validated."""
    if value in PROFILES:
        return value
    if not value.lower().endswith(".json"):
        raise ValueError(
            f"unknown operator {value!r}: give {', '.join(PROFILES)} or a profile file (.json)"
        )
    base = (info.context or {}).get("base")
    path = Path(os.path.abspath(Path(base) / value if base is not None else value))
    load_profile(path)  # its ProfileError names the file and the field
    return str(path)


class ParadigmSpec(BaseModel):
    """A paradigm as explicit per-axis autonomy plus guidance (the blended paradigm)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    alpha: Vec3
    guidance: str = "none"

    @field_validator("alpha")
    @classmethod
    def _alpha(cls, v: Vec3) -> Vec3:
        if not all(0.0 <= a <= 1.0 for a in v):
            raise ValueError(f"alpha values must lie in [0, 1], got {list(v)}")
        return v

    @field_validator("guidance")
    @classmethod
    def _guidance(cls, v: str) -> str:
        if v not in GUIDANCE_MODES:
            raise ValueError(f"choose one of {', '.join(GUIDANCE_MODES)}")
        return v


class Factor(BaseModel):
    """One factor: a parameter path and the levels it takes (low first for two-level factors)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    path: str
    name: str = ""  # short name used in the analysis; defaults to the path's last part
    label: str = ""  # how a report writes it, e.g. "f_MAX"
    unit: str = ""
    levels: Annotated[list[Value], Field(min_length=1)]

    @model_validator(mode="after")
    def _check(self) -> Factor:
        valid = study_paths()
        if self.path not in valid:
            raise ValueError(unknown_path(self.path, valid))
        levels = [_check_study_value(self.path, v, valid[self.path]) for v in self.levels]
        if len(set(levels)) != len(levels):
            raise ValueError(f"{self.path}: levels must be distinct")
        object.__setattr__(self, "levels", levels)
        if not self.name:
            object.__setattr__(self, "name", self.path.split(".")[-1])
        if not self.name.isidentifier():
            raise ValueError(f"name {self.name!r} must be an identifier (letters, digits, _)")
        if not self.label:
            object.__setattr__(self, "label", self.name)
        return self


class StudySpec(BaseModel):
    """A whole study; see docs/studies.md for the file format."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")]
    description: str = ""
    seed: int = 0
    reps: Annotated[int, Field(ge=1, le=10_000)] = 1
    seeding: Literal["independent", "paired"] = "independent"
    paradigms: Annotated[list[str | ParadigmSpec], Field(min_length=1)] = ["full-teleoperation"]
    # built-in names or profile files (app/operators/profiles.py); results label them by name
    operators: Annotated[list[Annotated[str, AfterValidator(_operator)]], Field(min_length=1)] = [
        "expert"
    ]
    factors: list[Factor] = []
    fixed: dict[str, Value] = {}  # parameters set for every run
    metrics: Annotated[list[str], Field(min_length=1)] = list(METRICS[:4])
    analysis: Literal["none", "anova", "compare", "sweep"] = "none"
    claims: Literal["none", "paper-tuning", "paper-comparison"] = "none"
    alpha_level: Annotated[float, Field(gt=0.0, lt=1.0)] = 0.05
    # analysis = "sweep": the paradigms along the one numeric factor, against this paradigm
    baseline: str = "full-teleoperation"
    _profiles: dict[str, OperatorProfile] = PrivateAttr(default_factory=dict)  # by name

    @field_validator("paradigms")
    @classmethod
    def _paradigms(cls, v: list[str | ParadigmSpec]) -> list[str | ParadigmSpec]:
        for p in v:
            if isinstance(p, str) and p not in SLUGS:
                raise ValueError(f"unknown paradigm {p!r}; choose from {', '.join(SLUGS)}")
        return v

    @field_validator("metrics")
    @classmethod
    def _metrics(cls, v: list[str]) -> list[str]:
        for m in v:
            if m not in METRICS + PORT_METRICS:
                known = ", ".join(METRICS + PORT_METRICS)
                raise ValueError(f"unknown metric {m!r}; choose from {known}")
        return v

    @field_validator("fixed")
    @classmethod
    def _fixed(cls, v: dict[str, Value]) -> dict[str, Value]:
        valid = study_paths()
        out: dict[str, Value] = {}
        for path, value in v.items():
            if path not in valid:
                raise ValueError(unknown_path(path, valid))
            out[path] = _check_study_value(path, value, valid[path])
        return out

    @model_validator(mode="after")
    def _check(self) -> StudySpec:
        profiles = [load_profile(o) for o in self.operators]
        labels = [p.name for p in profiles]
        twice = sorted({n for n in labels if labels.count(n) > 1})
        if twice:
            raise ValueError(
                f"operators: more than one is named {twice[0]!r} (results label by name)"
            )
        self._profiles = dict(zip(labels, profiles, strict=True))
        names = [f.name for f in self.factors]
        if len(set(names)) != len(names):
            raise ValueError("factors: names must be unique (set name = ... to tell them apart)")
        paths = [f.path for f in self.factors]
        if len(set(paths)) != len(paths):
            raise ValueError("factors: each parameter path may appear once")
        if self.analysis == "anova":
            if not self.factors:
                raise ValueError("analysis = 'anova' needs at least one factor")
            bad = [f.name for f in self.factors if len(f.levels) != 2]
            if bad:
                raise ValueError(f"analysis = 'anova' needs two levels per factor: {bad}")
            if self.reps < 2 and len(self.factors) > 1:
                raise ValueError("analysis = 'anova' needs reps >= 2 for an error term")
        if self.analysis == "sweep":
            self._check_sweep()
        return self

    def _check_sweep(self) -> None:
        numeric = [
            f
            for f in self.factors
            if all(isinstance(v, int | float) and not isinstance(v, bool) for v in f.levels)
        ]
        onoff = [f for f in self.factors if sorted(f.levels) == [False, True]]
        if len(numeric) != 1 or len(self.factors) - 1 != len(onoff) or len(onoff) > 1:
            raise ValueError(
                "analysis = 'sweep' needs exactly one numeric factor (the swept one) and at "
                "most one with/without factor (levels false and true, e.g. port.passivity)"
            )
        f = numeric[0]
        if len(f.levels) < 2:
            raise ValueError(f"analysis = 'sweep' needs two or more numeric levels: {f.name}")
        if self.seeding != "paired":
            raise ValueError("analysis = 'sweep' needs seeding = 'paired' (its tests pair runs)")
        if self.baseline not in self.paradigms:
            raise ValueError(
                f"baseline {self.baseline!r} must be one of the study's paradigms (by name)"
            )

    def sweep_factors(self) -> tuple[Factor, Factor | None]:
        """A sweep's swept factor (numeric levels) and its with/without factor, if any."""
        onoff = [f for f in self.factors if sorted(f.levels) == [False, True]]
        swept = [f for f in self.factors if f not in onoff]
        return swept[0], (onoff[0] if onoff else None)

    def operator_names(self) -> list[str]:
        """The operators as results label them: a built-in's name, a profile file's ``name``."""
        return list(self._profiles)

    def operator_profile(self, name: str) -> OperatorProfile | None:
        """The profile a run of operator ``name`` carries; None for a built-in (a file may carry
        a built-in's name only with its very values: the same runs, the same cache keys)."""
        return None if name in PROFILES else self._profiles[name]

    def paradigm_objects(self) -> list[Paradigm]:
        out: list[Paradigm] = []
        for p in self.paradigms:
            try:
                out.append(preset(p) if isinstance(p, str) else blended(p.alpha, p.guidance))
            except ParadigmError as exc:
                raise StudyFileError(f"paradigms: {exc}") from None
        return out


def _first_error(exc: ValidationError) -> str:
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"]) or "study"
    msg = str(err["msg"]).removeprefix("Value error, ")
    return f"{where}: {msg}"


def parse_study(
    data: dict[str, Any], *, source: str = "study", base: Path | None = None
) -> StudySpec:
    """A validated study from parsed TOML; :class:`StudyFileError` names the offending field.

    Operator profile files are relative to ``base`` (the study file's folder), else to the
    working folder.
    """
    try:
        return StudySpec.model_validate(data, context={"base": base})
    except ValidationError as exc:
        raise StudyFileError(f"{source}: {_first_error(exc)}") from None


def load_study(path: str | Path) -> StudySpec:
    """Read and validate a study file (TOML)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as exc:
        raise StudyFileError(f"cannot read study file {p}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise StudyFileError(f"{p}: not valid TOML: {exc}") from None
    return parse_study(data, source=str(p), base=p.parent)


def builtin(name: str) -> StudySpec:
    """One of the shipped studies (``tune``, ``compare``, ``delay``, ``delay_passivity``)."""
    return load_study(STUDIES_DIR / f"{name}.toml")
