"""The simulated operator's per-run functions compiled for a batch
(:func:`app.core.kernels.per_run`)."""

from __future__ import annotations

from app.core.kernels import per_run
from app.operators import human

hand = per_run(human.hand_one, 3)
