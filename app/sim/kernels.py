"""The simulator's per-run functions compiled for a batch (:func:`app.core.kernels.per_run`)."""

from __future__ import annotations

from numba.extending import register_jitable

from app.core.kernels import per_run
from app.sim import gripper as gr
from app.sim import robot as rb
from app.sim import tracker as tr

for _f in (rb.tip_position, rb._lag, rb._pos):
    register_jitable(_f)

advance = per_run(rb.advance, 15)
item = per_run(gr.item_one, 14)
seen = per_run(tr.seen_one, 3)
