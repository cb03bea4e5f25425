"""The gripper and the cubes: a batch steps each run as that run alone, draws included."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.draws import RunStream, Streams
from app.core.scene import Scene
from app.sim.gripper import GripperParams, Item, step_items

SCENE = Scene()
P = GripperParams()


@pytest.mark.usefixtures("compiled_kernels")
def test_a_batch_steps_each_runs_cubes_as_that_run_alone() -> None:
    """60 runs whose tips wander over two cubes while their grippers switch at random: each
    run's cubes (status, position, timers, fall) after every step are those of the run stepped
    alone with the same draws (``RunStream``), to the bit; alone, the run reports the captures,
    releases and landings that happened."""
    n, steps, dt = 60, 600, 0.01
    rng = np.random.default_rng(11)
    seeds = list(range(100, 100 + n))
    streams = Streams(seeds, site="world")
    alone = [RunStream(s, site="world") for s in seeds]
    start = tuple(Item(SCENE.item_center(i)) for i in range(len(SCENE.items)))
    batch = start
    singles = [start for _ in range(n)]
    kinds: set[str] = set()
    centre = np.array(SCENE.item_center(0))
    tip = [np.full(n, centre[0]), np.full(n, centre[1]), np.full(n, centre[2] - 0.05)]
    grip = rng.random(n) < 0.5
    for k in range(steps):
        t = k * dt
        vel = [rng.normal(0.0, 0.05, n) for _ in range(3)]
        tip = [tip[j] + vel[j] * dt for j in range(3)]
        tip[2] = np.where(rng.random(n) < 0.05, centre[2] - 0.5 * SCENE.cube_size, tip[2])
        grip = np.where(rng.random(n) < 0.03, ~grip, grip)
        batch, _ = step_items(
            batch,
            gripper_on=grip,  # type: ignore[arg-type]
            tip=(tip[0], tip[1], tip[2]),
            tip_vel=(vel[0], vel[1], vel[2]),
            t=t,
            dt=dt,
            cube=SCENE.cube_size,
            table_z=SCENE.table_z,
            params=P,
            rng=streams,
        )
        for i in range(n):
            singles[i], events = step_items(
                singles[i],
                gripper_on=bool(grip[i]),
                tip=(float(tip[0][i]), float(tip[1][i]), float(tip[2][i])),
                tip_vel=(float(vel[0][i]), float(vel[1][i]), float(vel[2][i])),
                t=t,
                dt=dt,
                cube=SCENE.cube_size,
                table_z=SCENE.table_z,
                params=P,
                rng=alone[i],
            )
            kinds |= {e.kind for e in events}
            for b, s in zip(batch, singles[i], strict=True):
                assert bool(np.broadcast_to(b.status == s.status, (n,))[i]), (k, i)
                got = (*b.pos, b.release_in, b.t0, *b.p0, *b.vel)
                want = (*s.pos, s.release_in, s.t0, *s.p0, *s.vel)
                assert tuple(float(np.broadcast_to(g, (n,))[i]) for g in got) == want, (k, i)
    assert kinds == {"captured", "released", "landed"}
