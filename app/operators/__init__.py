"""Simulated human operators, so that trials and studies run without a person."""

from __future__ import annotations

from app.core.interfaces import Teleoperator
from app.operators.human import PROFILES, OperatorProfile, SimulatedOperator
from app.operators.profiles import ProfileError, load_profile, profile_dict

__all__ = [
    "PROFILES",
    "OperatorProfile",
    "ProfileError",
    "SimulatedOperator",
    "load_profile",
    "profile_dict",
]


def _is_teleoperator(operator: SimulatedOperator) -> Teleoperator:
    """Never called: mypy checks here that the simulated operator satisfies the protocol
    (structurally, so that ``app.accel`` can compile it)."""
    return operator
