"""sgm console: shared-control teleoperation of a soft-growing robot manipulator."""

from app import accel as _accel

_accel.activate()  # the compiled core, when `make accel` built it from these very sources
