"""Simulated human operators, so that trials and studies run without a person."""

from app.operators.human import PROFILES, OperatorProfile, SimulatedOperator

__all__ = ["PROFILES", "OperatorProfile", "SimulatedOperator"]
