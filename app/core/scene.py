"""Task layout: the table, the two cubes, their targets and the start pose.

All positions are in the robot base frame (metres): origin at the steering point, z along
gravity (down), so the table plane is ``z = table_z`` and "above the table" means smaller z.
A scene file is JSON with exactly these fields; pydantic names the field when one is wrong.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.core.vectors import Vec3

Vec2 = tuple[float, float]

Finite = Annotated[float, Field(allow_inf_nan=False)]


class SceneObject(BaseModel):
    """A cube or a target on the table, identified by name and colour."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str
    xy: tuple[Finite, Finite]
    color: str = Field(default="#888888", pattern=r"^#[0-9a-fA-F]{6}$")


class Scene(BaseModel):
    """The pick-and-place layout: item i goes to target i, in order."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    table_z: Finite = Field(default=0.70, gt=0.1, le=2.0, description="table plane, m below base")
    cube_size: Finite = Field(default=0.03, gt=0.0, le=0.2, description="cube edge, m")
    target_radius: Finite = Field(default=0.03, gt=0.0, le=0.2, description="drawn radius, m")
    start_tip: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.45)
    items: tuple[SceneObject, ...] = (
        SceneObject(name="item_1", xy=(-0.15, -0.12), color="#d62728"),
        SceneObject(name="item_2", xy=(0.15, 0.15), color="#2ca02c"),
    )
    targets: tuple[SceneObject, ...] = (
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
        """A copy with some objects moved (e.g. after a workspace scan)."""
        unknown = set(positions) - {o.name for o in (*self.items, *self.targets)}
        if unknown:
            raise ValueError(f"unknown scene objects: {sorted(unknown)}")

        def moved(o: SceneObject) -> SceneObject:
            return o.model_copy(update={"xy": positions[o.name]}) if o.name in positions else o

        return self.model_copy(
            update={
                "items": tuple(moved(o) for o in self.items),
                "targets": tuple(moved(o) for o in self.targets),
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
