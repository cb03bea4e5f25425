"""The contracts every other package builds on: vectors, the task layout, the cable kinematics,
the values that cross between parts (motor commands, observations, operator commands and views)
and the two device interfaces. It imports nothing else of ``app``."""
