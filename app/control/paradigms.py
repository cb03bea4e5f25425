"""The six shared-control paradigms as one mechanism: per-axis autonomy plus a guidance mode.

d_i = alpha_i a_i + (1 - alpha_i) c_i, where c is the operator's command and a the autonomous
command, which moves toward the goal at a bounded speed (never jumps to it). alpha in [0, 1]^3;
any alpha/guidance that is not a preset is the paper's future-work "blended" paradigm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

from app.core import num
from app.core.vectors import Vec3

Guidance = Literal["none", "assist-as-needed", "fixed"]
GUIDANCE_MODES: tuple[Guidance, ...] = get_args(Guidance)
BLENDED = "blended"


class ParadigmError(ValueError):
    """An unknown slug, or an alpha/guidance out of range."""


@dataclass(frozen=True, slots=True)
class Paradigm:
    name: str
    alpha: Vec3
    guidance: Guidance

    @property
    def eversion_automated(self) -> bool:
        """Automated eversion turns on goal selection's lifting phases."""
        return self.alpha[2] >= 1.0


PRESETS: dict[str, Paradigm] = {
    p.name: p
    for p in (
        Paradigm("full-teleoperation", (0.0, 0.0, 0.0), "none"),
        Paradigm("assist-as-needed", (0.0, 0.0, 0.0), "assist-as-needed"),
        Paradigm("fixed-assistance", (0.0, 0.0, 0.0), "fixed"),
        Paradigm("msae", (0.0, 0.0, 1.0), "none"),
        Paradigm("asme", (1.0, 1.0, 0.0), "none"),
        Paradigm("mostly-autonomous", (1.0, 1.0, 1.0), "none"),
    )
}
SLUGS: tuple[str, ...] = tuple(PRESETS)


def preset(slug: str) -> Paradigm:
    try:
        return PRESETS[slug]
    except KeyError:
        raise ParadigmError(
            f"unknown paradigm {slug!r}; choose one of {', '.join(SLUGS)} or give alpha"
        ) from None


def blended(alpha: tuple[float, ...] | list[float], guidance: str = "none") -> Paradigm:
    """A paradigm from explicit weights; named after a preset when it equals one."""
    if len(alpha) != 3:
        raise ParadigmError(f"alpha needs 3 values (x, y, z), got {len(alpha)}")
    if not all(isinstance(a, int | float) and math.isfinite(a) and 0.0 <= a <= 1.0 for a in alpha):
        raise ParadigmError(f"alpha values must be numbers in [0, 1], got {list(alpha)}")
    if guidance not in GUIDANCE_MODES:
        raise ParadigmError(f"unknown guidance {guidance!r}; choose one of {GUIDANCE_MODES}")
    a = (float(alpha[0]), float(alpha[1]), float(alpha[2]))
    for p in PRESETS.values():
        if p.alpha == a and p.guidance == guidance:
            return p
    return Paradigm(BLENDED, a, guidance)


def blend(alpha: Vec3, auto: Vec3, cmd: Vec3) -> Vec3:
    """The desired tip position d from the two commands."""
    return (
        alpha[0] * auto[0] + (1.0 - alpha[0]) * cmd[0],
        alpha[1] * auto[1] + (1.0 - alpha[1]) * cmd[1],
        alpha[2] * auto[2] + (1.0 - alpha[2]) * cmd[2],
    )


def ramp(current: Vec3, target: Vec3, max_step: float) -> Vec3:
    """Move each weight toward its target by at most ``max_step`` (bumpless switching)."""
    return (
        current[0] + num.clamp(target[0] - current[0], -max_step, max_step),
        current[1] + num.clamp(target[1] - current[1], -max_step, max_step),
        current[2] + num.clamp(target[2] - current[2], -max_step, max_step),
    )


def autonomy_step(
    auto: Vec3, goal: Vec3, desired: Vec3, alpha: Vec3, *, steer_step: float, evert_step: float
) -> Vec3:
    """The autonomous command: parked on d along manual axes, else toward g at bounded speed.

    Steering (x, y) and eversion (z) are separate actuators, so each has its own speed bound.
    """
    on = (alpha[0] > 0.0, alpha[1] > 0.0, alpha[2] > 0.0)
    a = [num.where(on[i], auto[i], desired[i]) for i in range(3)]
    dx = num.where(on[0], goal[0] - a[0], 0.0)
    dy = num.where(on[1], goal[1] - a[1], 0.0)
    dz = num.where(on[2], goal[2] - a[2], 0.0)
    n = num.hypot(dx, dy)
    near = n <= steer_step
    s = num.where(near, 1.0, steer_step / num.where(near, 1.0, n))
    dz = num.clamp(dz, -evert_step, evert_step)
    return (a[0] + s * dx, a[1] + s * dy, a[2] + dz)
