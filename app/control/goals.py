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
    if tip[2] <= height:
        return (0.0, 0.0, max(tip[2] - height, 0.0))
    s = 1.0 - height / tip[2]
    return (tip[0] * s, tip[1] * s, tip[2] * s)


def start(scene: Scene) -> GoalState:
    return GoalState("grasping", 0, scene.item_grasp_point(0))


def step_goal(
    state: GoalState,
    *,
    tip: Vec3,
    grasped: bool,
    eversion_automated: bool,
    scene: Scene,
    params: GoalParams,
) -> GoalState:
    """One transition check; phases may chain within a call (the reference loops until stable)."""
    phase, item, goal = state.phase, state.item, state.goal
    lifted_z = scene.table_z - params.lift_height_m
    for _ in range(len(PHASES) + 1):
        if phase == "grasping" and grasped:
            if eversion_automated:
                phase, goal = "lifting-with-item", lift_goal(tip, params.lift_height_m)
            else:
                phase, goal = "placing", scene.target_place_point(item)
        elif phase == "lifting-with-item" and tip[2] <= lifted_z:
            phase, goal = "placing", scene.target_place_point(item)
        elif phase == "placing" and not grasped:
            if item + 1 >= len(scene.items):  # the task ends with the last cube placed
                phase, goal = "done", tip
            elif eversion_automated:
                phase, goal = "lifting-without-item", lift_goal(tip, params.lift_height_m)
            else:
                phase, item, goal = _next_item(item, scene, tip)
        elif phase == "lifting-without-item" and tip[2] <= lifted_z:
            phase, item, goal = _next_item(item, scene, tip)
        else:
            break
    if phase == "done":
        goal = tip
    if phase == state.phase and item == state.item and goal == state.goal:
        return state  # the common case: nothing happened this tick
    return GoalState(phase, item, goal)


def _next_item(item: int, scene: Scene, tip: Vec3) -> tuple[Phase, int, Vec3]:
    if item + 1 < len(scene.items):
        return "grasping", item + 1, scene.item_grasp_point(item + 1)
    return "done", item, tip
