"""The 3D view: the robot, the task and the assistance vector in viser."""
