"""One sample as a ``foxglove.SceneUpdate``: what the 3D view draws, for Foxglove's 3D panel.

The same geometry as the console's 3D view (app/viz/geometry.py, the z-up ``world`` frame):
the robot's body as a line strip from the base to the tip, the gripper (green while on), the
cubes, the targets, the table, the goal and the blue assistance arrow (absent while the force
is zero). Each entity keeps its id from sample to sample, so each update replaces the last and
Foxglove shows at any time the scene of the sample before it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from foxglove_schemas_protobuf.ArrowPrimitive_pb2 import ArrowPrimitive
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp

from app.core.scene import Scene
from app.episode.samples import Sample
from app.viz.geometry import BASE_HEIGHT, BLUE, FORCE_SCALE, frame_geometry, rgb, to_world

FRAME_ID = "world"  # z up, the base 0.76 m above the floor (app/viz/geometry.py)
BODY_M = 0.022  # the body's thickness, as the 3D view draws it
GRIPPER_M = 0.036
GOAL_M = 0.024


def _color(c: tuple[int, int, int], a: float = 1.0) -> Color:
    return Color(r=c[0] / 255, g=c[1] / 255, b=c[2] / 255, a=a)


def _at(p: Sequence[float], q: Quaternion | None = None) -> Pose:
    return Pose(position=Vector3(x=p[0], y=p[1], z=p[2]), orientation=q or Quaternion(w=1.0))


def _x_to(d: Sequence[float]) -> Quaternion:
    """The rotation taking +x (an arrow's axis in Foxglove) onto the unit vector ``d``."""
    w = 1.0 + d[0]
    if w < 1e-9:  # d = -x: half a turn about z
        return Quaternion(z=1.0, w=0.0)
    x, y, z = 0.0, -d[2], d[1]  # (1, 0, 0) x d
    n = math.sqrt(w * w + y * y + z * z)
    return Quaternion(x=x / n, y=y / n, z=z / n, w=w / n)


def timestamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def scene_update(s: Sample, scene: Scene, *, ns: int) -> SceneUpdate:
    """The scene at sample ``s`` (logged at ``ns``), one entity per kind of thing."""
    g = frame_geometry(s)
    stamp = timestamp(ns)

    def entity(name: str) -> SceneEntity:
        return SceneEntity(timestamp=stamp, frame_id=FRAME_ID, id=name)

    robot = entity("robot")
    robot.lines.append(
        LinePrimitive(
            type=LinePrimitive.LINE_STRIP,
            pose=_at((0.0, 0.0, 0.0)),
            thickness=BODY_M,
            points=[Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in g["body"]],
            color=_color((235, 235, 225)),
        )
    )
    grip = (40, 200, 120) if s.gripper else (90, 90, 100)
    robot.spheres.append(
        SpherePrimitive(
            pose=_at(g["tip"]),
            size=Vector3(x=GRIPPER_M, y=GRIPPER_M, z=GRIPPER_M),
            color=_color(grip),
        )
    )
    cubes = entity("cubes")
    for item, p in zip(scene.items, g["items"], strict=False):
        if all(math.isfinite(v) for v in p):
            size = Vector3(x=scene.cube_size, y=scene.cube_size, z=scene.cube_size)
            cubes.cubes.append(CubePrimitive(pose=_at(p), size=size, color=_color(rgb(item.color))))
    table = BASE_HEIGHT - scene.table_z
    targets = entity("targets")
    for t in scene.targets:
        width = 2 * scene.target_radius
        targets.cylinders.append(
            CylinderPrimitive(
                pose=_at(to_world((t.xy[0], t.xy[1], scene.table_z - 0.001))),
                size=Vector3(x=width, y=width, z=0.002),
                bottom_scale=1.0,
                top_scale=1.0,
                color=_color(rgb(t.color)),
            )
        )
    targets.cubes.append(
        CubePrimitive(
            pose=_at((0.0, 0.0, table - 0.015)),
            size=Vector3(x=1.1, y=1.0, z=0.03),
            color=_color((205, 200, 190)),
        )
    )
    goal = entity("goal")
    goal.spheres.append(
        SpherePrimitive(
            pose=_at(g["goal"]),
            size=Vector3(x=GOAL_M, y=GOAL_M, z=GOAL_M),
            color=_color((250, 200, 0), 0.8),
        )
    )
    assistance = entity("assistance")
    length = FORCE_SCALE * g["force_n"]
    if length > 1e-9:
        tip, head = g["arrow"][0]
        d = [(float(head[i]) - float(tip[i])) / length for i in range(3)]
        head_m = min(0.02, 0.5 * length)
        assistance.arrows.append(
            ArrowPrimitive(
                pose=_at(g["tip"], _x_to(d)),
                shaft_length=length - head_m,
                shaft_diameter=0.008,
                head_length=head_m,
                head_diameter=0.02,
                color=_color(BLUE),
            )
        )
    return SceneUpdate(entities=[robot, cubes, targets, goal, assistance])
