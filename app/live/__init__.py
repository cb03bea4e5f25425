"""The real-time runtime: the control loop's own thread, its deadlines, the watchdog and command
latch, and the fan-out of each tick to the clients. The web layer (:mod:`app.api`) is a thin
shell over it."""
