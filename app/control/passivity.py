"""Time-domain passivity observer and controller (Ryu and Hannaford's kind) for a device port.

A force rendered from delayed information can put out more energy than the operator put in:
the hand oscillates and the oscillation grows. The observer sums the energy the device has
generated at its port, each sample

    E(n) = E(n-1) + F(n) . v(n) dt + dU(n)

(F the force the device applies to the hand, v the handle velocity, dU the energy the rendered
field stores over the step, so that a fixed conservative field reads as lossless). While E
stays at or below ``budget`` nothing changes. Once it would exceed it, the controller adds a
damper of coefficient alpha = (E - budget) / (|v|^2 dt) against the motion, which dissipates
exactly the excess in this sample, so E never passes the budget by more than what the
``alpha_max`` cap (a damper the device can render without chattering) leaves over.

Pure functions on a frozen state, so the bridge, its tests and a replay get the same result.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.core.vectors import Vec3


@dataclass(frozen=True, slots=True, kw_only=True)
class PassivityParams:
    budget: float = 0.0  # J the port may generate before the controller acts
    alpha_max: float = 40.0  # N s/m: the largest damper the device renders stably
    min_speed: float = 1e-4  # m/s: below it the damper would be a division by ~0


@dataclass(frozen=True, slots=True)
class PassivityState:
    energy: float = 0.0  # J generated at the port so far (observer), after the controller
    dissipated: float = 0.0  # J the controller has taken out
    alpha: float = 0.0  # N s/m applied at the last sample


def observe(
    state: PassivityState,
    *,
    force: Vec3,
    velocity: Vec3,
    dt: float,
    params: PassivityParams,
    stored: float = 0.0,
    control: bool = True,
) -> tuple[PassivityState, Vec3]:
    """One sample: the force to render instead of ``force`` (``control=False``: observe only).

    ``stored`` is the energy the rendered field stored over this step (0 for a plain force).
    """
    out = force[0] * velocity[0] + force[1] * velocity[1] + force[2] * velocity[2]
    energy = state.energy + out * dt + stored
    excess = energy - params.budget
    v2 = velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2
    if not control or excess <= 0.0 or v2 < params.min_speed**2:
        return PassivityState(energy, state.dissipated, 0.0), force
    alpha = min(excess / (v2 * dt), params.alpha_max)
    taken = alpha * v2 * dt
    f = (
        force[0] - alpha * velocity[0],
        force[1] - alpha * velocity[1],
        force[2] - alpha * velocity[2],
    )
    return PassivityState(energy - taken, state.dissipated + taken, alpha), f
