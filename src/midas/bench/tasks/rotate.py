"""T3 rotate: "Rotate the {dragged_obj} <A> degrees." (spec/vima-bench.md §2).

The angle is prompt text, never a placeholder (§11.1). Rotation is clockwise seen from above: target yaw =
start yaw − A, checked within 15° modulo the object's symmetry, position within 0.1 m of the start."""

from __future__ import annotations

import numpy as np

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.tasks.base import (
    ROT_EPS,
    Action,
    ObjectDraw,
    Scene,
    Task,
    in_workspace,
    pick_place_action,
    rotation_error,
    wrap_angle,
)  # fmt: skip
from midas.bench.tasks.rules import distractor_conflict

ANGLES = (30, 60, 90, 120, 150)


class Rotate(Task):
    name = "rotate"
    oracle_max_steps = 3
    default_sets = {"dragged_shapes": S.ROTATION_SHAPES, "dragged_textures": X.BASE_ORDER}

    def reset(self, scene: Scene) -> None:
        shape = scene.choice(self.shapes("dragged_shapes"))
        textures = self.textures("dragged_textures")
        texture = scene.choice(textures)
        self.angle = int(scene.choice(ANGLES))
        self.target = scene.spawn(shape, texture, fixed=False, role="dragged")
        d_shape = scene.choice(self.shapes("dragged_shapes"))
        self.distractor = scene.spawn(
            d_shape, scene.choice(textures, exclude=[texture]), fixed=False, role="distractor"
        )
        pos, yaw = scene.world.pose(self.target.body_id)
        self.goal_xy, self.goal_yaw = pos[:2].copy(), wrap_angle(yaw - np.deg2rad(self.angle))
        self.prompt = f"Rotate the {{dragged_obj}} {self.angle} degrees."
        self.prompt_assets = {"dragged_obj": scene.object_asset(ObjectDraw(shape, texture, self.target.size))}

    def _rotated(self, scene: Scene) -> bool:
        _, yaw = scene.world.pose(self.target.body_id)
        return rotation_error(yaw, self.goal_yaw, self.target.shape.symmetry) <= ROT_EPS

    def oracle(self, scene: Scene) -> Action | None:
        world = scene.world
        if self._rotated(scene) and self.within(world, self.target, self.goal_xy, self.pos_eps * 0.5):
            return None
        _, yaw = world.pose(self.target.body_id)
        return pick_place_action(world, self.target.body_id, self.goal_xy, wrap_angle(self.goal_yaw - yaw))

    def check(self, scene: Scene) -> tuple[bool, bool]:
        """The original's rules: the goal (in place, turned) met at the end of a step is success, unless the
        distractor rule fires (the distractor within eps of the goal, or the target within eps of the distractor
        and turned like it); the target leaving the workspace is a failure."""
        world = scene.world
        if distractor_conflict(world, [self.target], [self.goal_xy], [self.distractor], self.pos_eps, True):
            return False, True
        if self.within(world, self.target, self.goal_xy, self.pos_eps) and self._rotated(scene):
            return True, False
        return False, not in_workspace(world.xy(self.target.body_id))
