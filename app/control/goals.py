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
from typing import Literal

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
    low = tip[2] <= height
    if num.all_(low):
        return (0.0, 0.0, num.maximum(tip[2] - height, 0.0))
    s = 1.0 - height / num.where(low, 1.0, tip[2])
    if not num.any_(low):
        return (tip[0] * s, tip[1] * s, tip[2] * s)
    return (
        num.where(low, 0.0, tip[0] * s),
        num.where(low, 0.0, tip[1] * s),
        num.where(low, num.maximum(tip[2] - height, 0.0), tip[2] * s),
    )


def start(scene: Scene) -> GoalState:
    return GoalState("grasping", 0, scene.item_grasp_point(0))


_POINTS: dict[int, tuple[Scene, tuple[Vec3, ...], tuple[Vec3, ...]]] = {}


def _points(scene: Scene) -> tuple[tuple[Vec3, ...], tuple[Vec3, ...]]:
    """The scene's grasp and place points, computed once per scene."""
    hit = _POINTS.get(id(scene))
    if hit is None or hit[0] is not scene:
        n = len(scene.items)
        grasp = tuple(scene.item_grasp_point(i) for i in range(n))
        place = tuple(scene.target_place_point(i) for i in range(n))
        if len(_POINTS) > 64:
            _POINTS.clear()
        hit = _POINTS[id(scene)] = (scene, grasp, place)
    return hit[1], hit[2]


def _set(mask: Flag, new: Vec3, old: Vec3) -> Vec3:
    return (num.where(mask, new[0], old[0]), num.where(mask, new[1], old[1]),
            num.where(mask, new[2], old[2]))  # fmt: skip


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

    Per run in a batch (:mod:`app.core.num`): the phases are then string arrays, the items int
    arrays. ``eversion_automated`` is the paradigm's, one for the whole batch.
    """
    phase, item, goal = state.phase, state.item, state.goal
    lifted_z = scene.table_z - params.lift_height_m
    n = len(scene.items)
    grasp_points, place_points = _points(scene)
    lifted = tip[2] <= lifted_z
    for _ in range(len(PHASES) + 1):
        grab = (phase == "grasping") & grasped
        up = (phase == "lifting-with-item") & lifted
        drop = (phase == "placing") & num.not_(grasped)
        clear = (phase == "lifting-without-item") & lifted
        if not num.any_(grab | up | drop | clear):
            break
        last = item + 1 >= n
        finish = (drop | clear) & last  # the task ends with the last cube placed
        if eversion_automated:
            lift = grab | (drop & num.not_(last))
            place = up
            advance = clear & num.not_(last)
        else:
            lift = False
            place = grab
            advance = drop & num.not_(last)
        if num.any_(lift):
            was = phase
            phase = num.where(lift, num.where(was == "grasping", "lifting-with-item",
                                              "lifting-without-item"), phase)  # fmt: skip
            goal = _set(lift, lift_goal(tip, params.lift_height_m), goal)
        if num.any_(place):
            phase = num.where(place, "placing", phase)
            goal = _set(place, num.pick(place_points, item), goal)
        if num.any_(advance):  # the next item (``finish`` covers the last)
            phase = num.where(advance, "grasping", phase)
            goal = _set(advance, num.pick(grasp_points, item + 1), goal)
            item = num.where(advance, item + 1, item)
        if num.any_(finish):
            phase = num.where(finish, "done", phase)
    done = phase == "done"
    if num.any_(done):
        goal = _set(done, tip, goal)
    same = (phase == state.phase) & (item == state.item) & (goal[0] == state.goal[0])
    same = same & (goal[1] == state.goal[1]) & (goal[2] == state.goal[2])
    if num.all_(same):
        return state  # the common case: nothing happened this tick
    return GoalState(phase, item, goal)
