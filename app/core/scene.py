"""Task layout: the table, the two cubes, their targets and the start pose.

All positions are in the robot base frame (metres): origin at the steering point, z along
gravity (down), so the table plane is ``z = table_z`` and "above the table" means smaller z.
A scene file is JSON with exactly these fields; pydantic names the field when one is wrong.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, Strict, model_validator

from app.core.vectors import Vec3

Vec2 = tuple[float, float]

# strict: "0.1" and true are not numbers; finite: JSON has no NaN
Finite = Annotated[float, Strict(), Field(allow_inf_nan=False)]
# the workspace: no vine of this robot reaches past 1 m from the base in x or y (its full
# length is 1.1 m), so a position beyond is a typo, and one at 1e300 would put Infinity into
# every state frame's distances (which a browser's JSON.parse refuses)
WORKSPACE_M = 1.0
Coord = Annotated[Finite, Field(ge=-WORKSPACE_M, le=WORKSPACE_M)]
MAX_OBJECTS = 16


class SceneObject(BaseModel):
    """A cube or a target on the table, identified by name and colour."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1, max_length=64)
    xy: tuple[Coord, Coord]
    color: str = Field(default="#888888", pattern=r"^#[0-9a-fA-F]{6}$")


class Scene(BaseModel):
    """The pick-and-place layout: item i goes to target i, in order."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    table_z: Finite = Field(default=0.70, gt=0.1, le=2.0, description="table plane, m below base")
    cube_size: Finite = Field(default=0.03, gt=0.0, le=0.2, description="cube edge, m")
    target_radius: Finite = Field(default=0.03, gt=0.0, le=0.2, description="drawn radius, m")
    start_tip: tuple[Coord, Coord, Finite] = (0.0, 0.0, 0.45)
    items: Annotated[tuple[SceneObject, ...], Field(max_length=MAX_OBJECTS)] = (
        SceneObject(name="item_1", xy=(-0.15, -0.12), color="#d62728"),
        SceneObject(name="item_2", xy=(0.15, 0.15), color="#2ca02c"),
    )
    targets: Annotated[tuple[SceneObject, ...], Field(max_length=MAX_OBJECTS)] = (
        SceneObject(name="target_1", xy=(0.15, -0.12), color="#1f77b4"),
        SceneObject(name="target_2", xy=(-0.15, 0.15), color="#ff7f0e"),
    )

    @model_validator(mode="after")
    def _check(self) -> Scene:
        if len(self.items) == 0 or len(self.items) != len(self.targets):
            raise ValueError("items and targets: need one target per item, at least one item")
        if not 0.05 <= self.start_tip[2] < self.table_z:
            raise ValueError("start_tip: z must lie between 0.05 m and the table")
        names = [o.name for o in (*self.items, *self.targets)]
        if len(set(names)) != len(names):
            raise ValueError("items and targets: names must be unique")
        return self

    # Positions the controller aims at -------------------------------------------------
    def item_center(self, i: int) -> Vec3:
        """Centre of cube ``i`` resting on the table."""
        x, y = self.items[i].xy
        return (x, y, self.table_z - 0.5 * self.cube_size)

    def item_grasp_point(self, i: int) -> Vec3:
        """Where the gripper tip touches cube ``i``: the centre of its top face."""
        x, y = self.items[i].xy
        return (x, y, self.table_z - self.cube_size)

    def target_place_point(self, i: int) -> Vec3:
        """Where the gripper tip is when a held cube sits on target ``i``."""
        x, y = self.targets[i].xy
        return (x, y, self.table_z - self.cube_size)

    def with_positions(self, positions: dict[str, Vec2]) -> Scene:
        """A copy with some objects moved (e.g. after a workspace scan), validated again: a
        position outside the workspace raises ``ValueError`` (pydantic's) naming it."""
        unknown = set(positions) - {o.name for o in (*self.items, *self.targets)}
        if unknown:
            raise ValueError(f"unknown scene objects: {sorted(unknown)}")

        def moved(o: SceneObject) -> dict[str, object]:
            d = o.model_dump()
            if o.name in positions:
                x, y = positions[o.name]
                d["xy"] = (float(x), float(y))
            return d

        return Scene.model_validate(
            {
                **self.model_dump(),
                "items": [moved(o) for o in self.items],
                "targets": [moved(o) for o in self.targets],
            }
        )


def load_scene(path: str | Path) -> Scene:
    """Read a scene file; raises ``ValueError`` naming the bad field."""
    text = Path(path).read_text()
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from exc
    return Scene.model_validate(data)


def save_scene(scene: Scene, path: str | Path) -> None:
    Path(path).write_text(scene.model_dump_json(indent=2) + "\n")
