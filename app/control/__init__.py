"""Kinematics, low-level control, goal selection, assistance, paradigms and the tick."""
