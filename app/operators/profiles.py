"""Operator profiles as JSON files: what ``sgm operator show`` prints and ``--operator FILE``
reads.

The file's keys are exactly the fields of :class:`~app.operators.human.OperatorProfile`
(``dataclasses.fields``), every one required, no other; each value is in the unit :data:`FIELDS`
gives, all SI (seconds, metres, N/m) or dimensionless, the same numbers the model uses, so
nothing is converted either way. :func:`load_profile` checks every value (type, finiteness, the
range the model needs) and names the field and the file when one is wrong.
"""

from __future__ import annotations

import copyreg
import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any, NamedTuple

from app.operators.human import PROFILES, OperatorProfile


class ProfileError(ValueError):
    """A profile that cannot be used; the message names the file and the field."""


class FieldDoc(NamedTuple):
    """A field's unit, meaning and the range the model needs (``low`` inclusive or not)."""

    unit: str
    meaning: str
    low: float = 0.0
    low_open: bool = False  # True: must be > low (a divisor or a rate), else >= low
    high: float = math.inf  # inclusive


# units and ranges, one entry per field of OperatorProfile (a test holds them in step; the
# module refuses to import if they are not)
FIELDS: dict[str, FieldDoc] = {
    "name": FieldDoc("", "label in results: letters, digits, _ . - (not a path)"),
    "reaction_s": FieldDoc("s", "median reaction time (lognormal)"),
    "reaction_spread": FieldDoc("1", "lognormal sigma of the reaction time"),
    "hesitation_s": FieldDoc("s", "mean extra pause before a new submovement", low_open=True),
    "search_s": FieldDoc("s", "median time to find a new goal in the view (lognormal, sigma 0.4)"),
    "fitts_a": FieldDoc("s", "Fitts' law intercept of a submovement's duration"),
    "fitts_b": FieldDoc("s/bit", "Fitts' law slope"),
    "fitts_width_m": FieldDoc("m", "effective target width in Fitts' law", low_open=True),
    "lateral_sd_m": FieldDoc("m", "perception sd across the line of sight, at the goal"),
    "depth_sd_m": FieldDoc("m", "perception sd along the line of sight, at the goal"),
    "sd_per_m": FieldDoc("m/m", "extra perception sd per metre of tip-goal distance"),
    "endpoint_sd": FieldDoc("1", "motor noise, fraction of the submovement amplitude"),
    "accept_m": FieldDoc("m", "tip-goal distance that looks close enough to act", low_open=True),
    "settle_speed": FieldDoc("m/s", "tip speed that looks still", low_open=True),
    "premature_release": FieldDoc("1", "probability of releasing while the tip moves", high=1.0),
    "hand_stiffness": FieldDoc("N/m", "stiffness of the arm holding the device", low_open=True),
    "grasp_check_s": FieldDoc("s", "time to see whether the cube came along"),
    "rate_gain": FieldDoc("1/s", "tip speed (m/s) per metre of device travel", low_open=True),
    "device_max": FieldDoc("m", "device travel from the centre, each axis", low_open=True),
    "depth_compression": FieldDoc(
        "1", "share of the tip-goal depth interval not seen, judged once per approach", high=1.0
    ),
    "arrival_dwell_s": FieldDoc("s", "held still once the tip looks arrived, before a 2nd look"),
    "depth_reversal": FieldDoc(
        "1", "probability that a correction's depth component is reversed", high=1.0
    ),
    "primary_gain": FieldDoc(
        "1", "an approach's first submovement / the distance seen", low_open=True, high=2.0
    ),
}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
_NAMES = tuple(f.name for f in dataclasses.fields(OperatorProfile))
if tuple(FIELDS) != _NAMES:  # pragma: no cover - a field added to the model without its unit
    raise ImportError(f"FIELDS must list OperatorProfile's fields in order: {_NAMES}")


def profile_dict(profile: OperatorProfile) -> dict[str, Any]:
    """Every field of the profile, in the dataclass's order (what ``show --json`` prints)."""
    return {name: getattr(profile, name) for name in _NAMES}


def _from_fields(values: dict[str, Any]) -> OperatorProfile:
    return OperatorProfile(**values)


def _reduce(profile: OperatorProfile) -> tuple[Any, tuple[dict[str, Any]]]:
    return _from_fields, (profile_dict(profile),)


# A profile pickles by its field values: a study's run specs carry a file's profile to the
# process pool's workers, and the compiled core's frozen class cannot be unpickled field by field
# (FrozenInstanceError in every worker: a study with --operator FILE.json broke its pool)
copyreg.pickle(OperatorProfile, _reduce)


def check_profile(data: object, *, source: str) -> OperatorProfile:
    """A profile from parsed JSON; :class:`ProfileError` names ``source`` and the field."""
    if not isinstance(data, dict):
        raise ProfileError(f"{source}: expected a JSON object with the fields {', '.join(_NAMES)}")
    unknown = [k for k in data if k not in FIELDS]
    if unknown:
        raise ProfileError(
            f"{source}: unknown field {unknown[0]!r}; the fields are {', '.join(_NAMES)}"
        )
    values: dict[str, Any] = {}
    for name, doc in FIELDS.items():
        if name not in data:
            raise ProfileError(f"{source}: missing field {name!r} ({doc.meaning})")
        values[name] = _check_field(name, data[name], doc, source=source)
    profile = OperatorProfile(**values)
    same = PROFILES.get(profile.name)
    if same is not None and same != profile:  # a result labelled naive is always the built-in
        other = next(n for n in _NAMES if getattr(same, n) != getattr(profile, n))
        raise ProfileError(
            f"{source}: field 'name': {profile.name!r} is a built-in profile's name but field "
            f"{other!r} differs from it; give the profile a name of its own"
        )
    return profile


def with_fields(
    profile: OperatorProfile, values: dict[str, object], *, prefix: str = ""
) -> OperatorProfile:
    """``profile`` with some numeric fields set, each checked as a file's would be, an error
    naming ``prefix + field`` (the name stays: the changed fields go with the run, e.g. a
    study's parameters)."""
    checked: dict[str, Any] = {}
    for name, value in values.items():
        if name == "name" or name not in FIELDS:
            numeric = [n for n in _NAMES if n != "name"]
            raise ProfileError(
                f"{prefix}{name}: not an operator field; the fields are {', '.join(numeric)}"
            )
        checked[name] = _check_field(name, value, FIELDS[name], where=f"{prefix}{name}")
    return dataclasses.replace(profile, **checked)


def _check_field(
    name: str, value: object, doc: FieldDoc, *, source: str = "", where: str = ""
) -> object:
    where = where or f"{source}: field {name!r}"
    if name == "name":
        if not isinstance(value, str) or not _NAME.match(value):
            raise ProfileError(
                f"{where}: expected 1-64 letters, digits, _ . - (starting with a letter or "
                f"digit), got {value!r}"
            )
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ProfileError(f"{where}: expected a number ({doc.unit}), got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ProfileError(f"{where}: must be finite, got {value!r}")
    if x < doc.low or (doc.low_open and x == doc.low) or x > doc.high:
        low = f"> {doc.low:g}" if doc.low_open else f">= {doc.low:g}"
        high = "" if math.isinf(doc.high) else f" and <= {doc.high:g}"
        raise ProfileError(f"{where}: must be {low}{high} ({doc.unit}), got {value!r}")
    return x


def load_profile(path_or_name: str | Path) -> OperatorProfile:
    """A built-in profile by name (``expert``, ``naive``) or one read from a JSON file.

    Anything that is not a built-in name is a file; a name that is neither is refused with the
    built-ins listed, so a typo does not read as a missing file only.
    """
    text = str(path_or_name)
    if isinstance(path_or_name, str) and text in PROFILES:
        return PROFILES[text]
    path = Path(path_or_name)
    if not isinstance(path_or_name, Path) and path.suffix.lower() != ".json":
        raise ProfileError(
            f"unknown operator {text!r}: give {', '.join(PROFILES)} or a profile file (.json)"
        )
    try:
        raw = path.read_text()
    except OSError as exc:
        raise ProfileError(f"cannot read operator profile {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ProfileError(f"{path}: not valid JSON (not UTF-8 text)") from None
    try:
        data = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise ProfileError(f"{path}: not valid JSON: {exc}") from None
    return check_profile(data, source=str(path))
