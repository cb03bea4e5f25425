"""Simulated robot, gripper, items, task layout and synthetic cameras."""
