"""A device's mapping: its frame and units to the protocol's ``command.vector``, forces back.

protocol axis i = signs[i] * scale * device axis ``axes[i]`` (plus the clutch offset in position
mode); forces go back through the transpose, times ``force_scale``, capped at ``max_force``.
Each device has a JSON file of defaults next to this module (``mappings/<device>.json``);
``--mapping FILE`` replaces it (any field left out keeps the default).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

from app.core.messages import Device, Mode
from app.core.vectors import ZERO, Vec3

# the package's files, not this module's neighbours: compiled (app.accel), this module lives in
# the build's directory, where the mapping files are not
_DIR = Path(str(resources.files("app.devices.haptic").joinpath("mappings")))


@dataclass(frozen=True, slots=True, kw_only=True)
class BridgeMapping:
    protocol_device: Device = "haptic"  # which of the server's mappings the vector is for
    mode: Mode = "position"
    axes: tuple[int, int, int] = (0, 1, 2)
    signs: Vec3 = (1.0, 1.0, 1.0)
    scale: float = 1.0  # protocol units per device unit
    force_scale: float = 1.0  # device N per protocol N
    max_force: float = 7.0  # N the device may be asked for
    # button index per role; -1: the device has none
    buttons: dict[str, int] = field(
        default_factory=lambda: {"gripper": 0, "grasped": 1, "clutch": 2, "estop": 3}
    )


def load_mapping(device: str, path: str | None = None) -> BridgeMapping:
    """The device's defaults, overridden by ``path`` (``ValueError`` with one line if bad)."""
    m = (
        _from_json(BridgeMapping(), _DIR / f"{device}.json")
        if (_DIR / f"{device}.json").exists()
        else BridgeMapping()
    )
    return _from_json(m, Path(path)) if path else m


def _from_json(base: BridgeMapping, path: Path) -> BridgeMapping:
    try:
        data: Any = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read mapping {path}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ValueError(f"mapping {path} is not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"mapping {path}: expected a JSON object")
    known = {f.name for f in fields(BridgeMapping)}
    extra = sorted(set(data) - known - {"comment"})
    if extra:
        raise ValueError(f"mapping {path}: unknown fields {extra}; known: {sorted(known)}")
    kw: dict[str, Any] = {k: v for k, v in data.items() if k in known}
    if "axes" in kw:
        kw["axes"] = tuple(int(a) for a in kw["axes"])
        if sorted(kw["axes"]) != [0, 1, 2]:
            raise ValueError(f"mapping {path}: axes must be a permutation of 0, 1, 2")
    if "signs" in kw:
        kw["signs"] = tuple(float(s) for s in kw["signs"])
        if len(kw["signs"]) != 3 or any(abs(s) != 1.0 for s in kw["signs"]):
            raise ValueError(f"mapping {path}: signs must be three of 1 or -1")
    for key in ("scale", "force_scale", "max_force"):
        if key in kw and not (isinstance(kw[key], int | float) and math.isfinite(kw[key])):
            raise ValueError(f"mapping {path}: {key} must be a number")
    if kw.get("mode", "position") not in ("position", "rate"):
        raise ValueError(f"mapping {path}: mode must be position or rate")
    if kw.get("protocol_device", "haptic") not in ("haptic", "gamepad", "keyboard"):
        raise ValueError(f"mapping {path}: protocol_device must be haptic, gamepad or keyboard")
    if "buttons" in kw:
        kw["buttons"] = {**base.buttons, **{str(k): int(v) for k, v in kw["buttons"].items()}}
    return replace(base, **kw)


def to_protocol(p: Vec3, m: BridgeMapping) -> Vec3:
    """Device position (or deflection) to protocol axes."""
    return (
        m.signs[0] * m.scale * p[m.axes[0]],
        m.signs[1] * m.scale * p[m.axes[1]],
        m.signs[2] * m.scale * p[m.axes[2]],
    )


def to_device(force: Vec3, m: BridgeMapping) -> Vec3:
    """A protocol-frame force to the device frame, scaled and capped at ``max_force``."""
    out = [0.0, 0.0, 0.0]
    for i in range(3):
        out[m.axes[i]] = m.signs[i] * m.force_scale * force[i]
    n = math.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2)
    if n > m.max_force > 0.0:
        out = [o * m.max_force / n for o in out]
    elif m.max_force <= 0.0:
        return ZERO
    return (out[0], out[1], out[2])


def button(buttons: tuple[bool, ...], m: BridgeMapping, role: str) -> bool:
    i = m.buttons.get(role, -1)
    return 0 <= i < len(buttons) and buttons[i]
