"""Goal selection: the paper's state machine over the pick-and-place task.

grasping (goal: the item) -> [lifting-with-item] -> placing (goal: its target) ->
[lifting-without-item] -> next item ... -> done (goal: the tip itself, so no force) as soon as
the last cube is released: there is no next goal to lift clear for. The lifting
phases exist only when eversion is automated: their goal is a point back along the body 150 mm
above the tip, which a human operator could not see, and the robot counts as lifted once the tip
is 150 mm or more above the table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from app.core import num
from app.core.num import Flag
from app.core.scene import Scene
from app.core.vectors import Vec3

Phase = Literal["grasping", "lifting-with-item", "placing", "lifting-without-item", "done"]
PHASES: tuple[Phase, ...] = (
    "grasping",
    "lifting-with-item",
    "placing",
    "lifting-without-item",
    "done",
)


@dataclass(frozen=True, slots=True, kw_only=True)
class GoalParams:
    lift_height_m: float = 0.15


@dataclass(frozen=True, slots=True)
class GoalState:
    phase: Phase = "grasping"
    item: int = 0  # zero-based index of the current item
    goal: Vec3 = (0.0, 0.0, 0.0)


def lift_goal(tip: Vec3, height: float) -> Vec3:
    """A point back along the body (towards the base) ``height`` above the tip."""
    return lift_goal_one(tip[0], tip[1], tip[2], height)


def lift_goal_one(x: float, y: float, z: float, height: float) -> tuple[float, float, float]:
    """:func:`lift_goal` of plain floats (a batch compiles it in :func:`goal_one`)."""
    if z <= height:
        low = z - height
        return (0.0, 0.0, 0.0 if low < 0.0 else low)  # max(z - height, 0.0) to the bit
    s = 1.0 - height / z
    return (x * s, y * s, z * s)


def start(scene: Scene) -> GoalState:
    return GoalState("grasping", 0, scene.item_grasp_point(0))


_POINTS: dict[int, tuple[Scene, tuple[Vec3, ...], tuple[Vec3, ...], Any, Any]] = {}


def _points(scene: Scene) -> tuple[tuple[Vec3, ...], tuple[Vec3, ...], Any, Any]:
    """The scene's grasp and place points (tuples, and (n, 3) arrays for a batch's kernel),
    computed once per scene."""
    hit = _POINTS.get(id(scene))
    if hit is None or hit[0] is not scene:
        n = len(scene.items)
        grasp = tuple(scene.item_grasp_point(i) for i in range(n))
        place = tuple(scene.target_place_point(i) for i in range(n))
        if len(_POINTS) > 64:
            _POINTS.clear()
        arrays = (np.array(grasp, dtype=float), np.array(place, dtype=float))
        hit = _POINTS[id(scene)] = (scene, grasp, place, *arrays)
    return hit[1], hit[2], hit[3], hit[4]


def step_goal(
    state: GoalState,
    *,
    tip: Vec3,
    grasped: Flag,
    eversion_automated: bool,
    scene: Scene,
    params: GoalParams,
) -> GoalState:
    """One transition check; phases may chain within a call (the reference loops until stable).

    Per run in a batch (:mod:`app.core.num`; compiled per run: :mod:`app.control.kernels`): the
    phases are then names per run, the items int arrays. ``eversion_automated`` is the
    paradigm's, one for the whole batch.
    """
    grasp, place, grasp_rows, place_rows = _points(scene)
    args = (
        num.index_in(PHASES, state.phase), state.item, *state.goal, *tip, grasped,
        eversion_automated, scene.table_z - params.lift_height_m, params.lift_height_m,
        len(scene.items),
    )  # fmt: skip
    if num.BATCHES and num.any_batch(*args):
        from app.control import kernels  # numba, loaded by the first batch only

        r = kernels.goal(*args, grasp_rows, place_rows)
        if not num.any_(r[5]):
            return state  # the common case: nothing happened this tick
        item = r[1].astype(np.int64)
    else:
        r = goal_one(*args, grasp, place)
        if not r[5]:
            return state
        item = r[1]
    return GoalState(num.name_in(PHASES, r[0]), item, (r[2], r[3], r[4]))


_GRASPING, _LIFT_WITH, _PLACING, _LIFT_WITHOUT, _DONE = 0, 1, 2, 3, 4  # places in PHASES


def goal_one(
    phase0: int, item0: int, g0_x: float, g0_y: float, g0_z: float,
    x: float, y: float, z: float, grasped: bool, automated: bool,
    lifted_z: float, lift_height: float, n: int,
    grasp: tuple[Vec3, ...], place: tuple[Vec3, ...],
) -> tuple[Any, ...]:  # fmt: skip
    """:func:`step_goal` on plain numbers (compiled as is for a batch, the points as (n, 3)
    arrays): the phase's place in :data:`PHASES`, the item, the goal, the tip, the grasp level,
    whether eversion is automated, the height that counts as lifted, the lift, the number of
    items and their grasp and place points. Returns (phase, item, goal, whether any changed).
    """
    phase, item, g_x, g_y, g_z = phase0, item0, g0_x, g0_y, g0_z
    lifted = z <= lifted_z
    for _ in range(6):  # (len(PHASES) + 1: every phase at most once)
        grab = phase == _GRASPING and grasped
        up = phase == _LIFT_WITH and lifted
        drop = phase == _PLACING and not grasped
        clear = phase == _LIFT_WITHOUT and lifted
        if not (grab or up or drop or clear):
            break
        last = item + 1 >= n
        finish = (drop or clear) and last  # the task ends with the last cube placed
        if automated:
            lift = grab or (drop and not last)
            put = up
            advance = clear and not last
        else:
            lift = False
            put = grab
            advance = drop and not last
        if lift:
            phase = _LIFT_WITH if phase == _GRASPING else _LIFT_WITHOUT
            g_x, g_y, g_z = lift_goal_one(x, y, z, lift_height)
        elif put:
            phase = _PLACING
            p = place[int(item)]  # (an index: a batch's kernel holds numbers as floats)
            g_x, g_y, g_z = p[0], p[1], p[2]
        elif advance:  # the next item (``finish`` covers the last)
            phase = _GRASPING
            p = grasp[int(item) + 1]
            g_x, g_y, g_z = p[0], p[1], p[2]
            item = item + 1
        elif finish:
            phase = _DONE
    if phase == _DONE:
        g_x, g_y, g_z = x, y, z
    same = phase == phase0 and item == item0 and g_x == g0_x and g_y == g0_y and g_z == g0_z
    return (phase, item, g_x, g_y, g_z, not same)
