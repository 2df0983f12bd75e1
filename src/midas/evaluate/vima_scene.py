"""The original VIMA-Bench's scene after reset, read as a `midas.bench.twin.SceneSpec` (the vima half of a twin).

What is read, and from where (facts about the original, read from its code; nothing of it is imported here):
- objects: `meta_info["obj_id_to_info"]` gives each body's shape and texture name, which midas shares; the pose
  and the axis-aligned box come from pybullet on the original's client; a body of mass 0 is fixed;
- sizes: the original draws its kitting shapes (letters, hexagon...) at a fixed mesh scale whatever size it
  sampled, so those get midas's middle size, which midas draws at the same box (`ShapeSpec.visible`); a ranged
  shape drawn at its sampled size (the container) gets the side its box implies at its yaw;
- the goal: the task's `goals` list, one `(objects, matches, target poses, ...)` entry per step in order, less
  the oracle-only ones (T4's distractor moved off a goal); each target pose is matched to the fixed object standing there (within `TARGET_MATCH`), else kept as a point;
- roles: a goal's objects are "dragged", matched targets "base", the task's `distractors` "distractor", and
  everything else "other".
Goals judged by zones (the sweeps, T12 and T13) have no point to go to and are refused (`ConfigError`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from midas.bench.assets import get_shape, get_texture
from midas.bench.twin import ObjectSpec, SceneSpec, Stage
from midas.bench.world import quat_yaw
from midas.errors import ConfigError

TARGET_MATCH = 0.03  # m: a goal's target pose is "that object" when it stands this close to the object's base
RESTING_BELOW = 0.005  # m: an object whose box starts lower than this stands on the table


def nominal_size(name: str, extent_xy: tuple[float, float], yaw: float) -> list[float]:
    """The midas size that draws `name` as the original does (module docstring); `extent_xy` is its box."""
    shape = get_shape(name)
    low, high = np.asarray(shape.size_low), np.asarray(shape.size_high)
    if shape.visible is not None or np.allclose(low, high):
        return [float(v) for v in (low + high) / 2]
    # A square footprint turned by yaw spans side * (|cos| + |sin|) along each axis.
    side = float(np.mean(extent_xy)) / (abs(np.cos(yaw)) + abs(np.sin(yaw)))
    scale = np.clip((side - low[0]) / (high[0] - low[0]), 0.0, 1.0)
    return [float(v) for v in low + scale * (high - low)]


def link_origin(p: Any, client: int, body: int) -> list[float]:
    """Where `body`'s link frame stands, in xy: the point the original placed it at (its goal poses name this
    point too). pybullet reports a body at its centre of mass, which the original's bowl and frame URDFs put
    0.01 m off that frame; a midas body's origin is the middle of its mesh, which is the frame's place."""
    pos, quat = p.getBasePositionAndOrientation(body, physicsClientId=client)
    offset = np.asarray(p.getDynamicsInfo(body, -1, physicsClientId=client)[3], np.float64)
    rot = np.asarray(p.getMatrixFromQuaternion(quat), np.float64).reshape(3, 3)
    return [float(v) for v in (np.asarray(pos) - rot @ offset)[:2]]


def read_scene(raw: Any, task: str) -> SceneSpec:
    """`raw` is the original env just after reset (`VimaBenchEnv.original`)."""
    import pybullet as p

    client = raw.client_id
    bodies = [int(b) for b in raw.meta_info["obj_id_to_info"]]
    index = {b: k for k, b in enumerate(bodies)}
    objects: list[ObjectSpec] = []
    for b in bodies:
        info = raw.meta_info["obj_id_to_info"][b]
        pos, quat = p.getBasePositionAndOrientation(b, physicsClientId=client)
        lo, hi = p.getAABB(b, physicsClientId=client)
        yaw = quat_yaw(quat)
        name, texture = str(info["obj_name"]), str(info["texture_name"])
        try:
            get_shape(name), get_texture(texture)
        except KeyError as err:
            raise ConfigError(f"{task}: the original's object {b} has no midas twin: {err.args[0]}") from None
        mass = p.getDynamicsInfo(b, -1, physicsClientId=client)[0]
        objects.append(ObjectSpec(
            shape=name, texture=texture, size=nominal_size(name, (hi[0] - lo[0], hi[1] - lo[1]), yaw),
            position=[*link_origin(p, client, b), float((lo[2] + hi[2]) / 2)], yaw=yaw, role="other",
            fixed=mass == 0, resting=lo[2] < RESTING_BELOW,
        ))  # fmt: skip
    stages: list[Stage] = []
    for goal in list(raw.task.goals):
        goal_objs, _, targets, _, _, metric, params, _ = goal
        if isinstance(params, dict) and params.get("oracle_only"):
            continue  # a move only the oracle makes (T4's distractor off a goal): no agent is judged by it
        if metric != "pose":
            raise ConfigError(f"{task}: the original judges it by {metric!r}, which a twin scene cannot describe")
        for (body, _), (t_pos, t_quat) in zip(goal_objs, targets):
            k = index[int(body)]
            objects[k].role = "dragged"
            near = [j for j, o in enumerate(objects) if o.fixed and j != k
                    and np.hypot(o.position[0] - t_pos[0], o.position[1] - t_pos[1]) <= TARGET_MATCH]  # fmt: skip
            stages.append(Stage(k, near[0] if near else None, [float(t_pos[0]), float(t_pos[1])], quat_yaw(t_quat)))
    for s in stages:
        if s.target is not None:
            objects[s.target].role = "base"
    for body, _ in getattr(raw.task, "distractors", None) or []:
        if objects[index[int(body)]].role == "other":
            objects[index[int(body)]].role = "distractor"
    params = {}
    angle = getattr(raw.task, "sampled_angle_of_rotation", None)
    if angle is not None:
        params["angle"] = int(round(np.degrees(float(angle))))  # the original draws radians
    spec = SceneSpec(task, str(raw.prompt), objects, stages, params)
    spec.validate()
    return spec
