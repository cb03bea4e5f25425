"""Workspace scan: locate the cubes and targets with calibrated RGB-D cameras.

Kept import-free on purpose: ``app.vision.synthetic`` imports the camera file model from here
while ``app.vision.scan`` imports the simulator, so eager imports would form a cycle.
"""

from __future__ import annotations
