"""T1 visual_manipulation: "Put the {dragged_obj_1} into the {base_obj}." (spec/vima-bench.md §2)."""

from __future__ import annotations

import numpy as np

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.tasks.base import (
    Action,
    ObjectDraw,
    SamplingError,
    Scene,
    Task,
    in_workspace,
    pick_place_action,
    symmetric_delta,
)
from midas.bench.tasks.rules import Latch, distractor_conflict

# The training object sets of the "put X into Y" tasks; the tasks that draw from them name this one definition.
PUT_INTO_SETS = {
    "dragged_shapes": S.DEFAULT_DRAGGED,
    "base_shapes": S.DEFAULT_BASE,
    "dragged_textures": X.DEFAULT_DRAGGED,
    "base_textures": X.DEFAULT_BASE,
}


class PutIntoTask(Task):
    """Shared machinery of the "put X into Y" family: one fixed base, dragged objects, distractors.

    Rules (the original's, docs/benchmark.md "Task rules, side by side"), after every step: a dragged object within
    eps of the base centre has met its goal for good; all met is success. Failure: the distractor rule
    (`rules.distractor_conflict`: a distractor within eps of the base, or a dragged object within eps of a
    distractor), or a dragged object whose goal is not met yet leaving the workspace."""

    def setup_put(self, scene: Scene, base, dragged: list, distractors: list) -> None:
        self.base, self.dragged, self.distractors = base, dragged, distractors
        self.placed = Latch(len(dragged))

    def oracle(self, scene: Scene) -> Action | None:
        world = scene.world
        base_xy = world.xy(self.base.body_id)
        _, base_yaw = world.pose(self.base.body_id)
        for obj in self.dragged:
            if not self.within(world, obj, base_xy, self.pos_eps * 0.5):
                _, yaw = world.pose(obj.body_id)
                delta = symmetric_delta(base_yaw - yaw, obj.shape.symmetry or 2 * np.pi)
                return pick_place_action(world, obj.body_id, base_xy, delta)
        return None

    def check(self, scene: Scene) -> tuple[bool, bool]:
        world = scene.world
        base_xy = world.xy(self.base.body_id)
        self.placed.update(self.within(world, o, base_xy, self.pos_eps) for o in self.dragged)
        if distractor_conflict(world, self.dragged, [base_xy], self.distractors, self.pos_eps):
            return False, True
        if self.placed.all:
            return True, False
        return False, any(not in_workspace(world.xy(o.body_id)) for o in self.placed.pending(self.dragged))


class VisualManipulation(PutIntoTask):
    name = "visual_manipulation"
    aliases = ("simple_manipulation",)
    oracle_max_steps = 3
    default_sets = PUT_INTO_SETS

    def reset(self, scene: Scene) -> None:
        dragged_shapes, base_shapes = self.shapes("dragged_shapes"), self.shapes("base_shapes")
        dragged_tex, base_tex = self.textures("dragged_textures"), self.textures("base_textures")
        base_shape, base_texture = scene.choice(base_shapes), scene.choice(base_tex)
        base = scene.spawn(base_shape, base_texture, fixed=True, role="base")
        shape, texture = scene.choice(dragged_shapes), scene.choice(dragged_tex)
        dragged = scene.spawn(shape, texture, fixed=False, role="dragged")
        # Distractor: any (shape, texture) of the union of both sets, except the two pairs already used.
        used = {(base_shape.name, base_texture.name), (shape.name, texture.name)}
        pairs = [
            (s, t) for s in dragged_shapes + base_shapes for t in dragged_tex + base_tex if (s.name, t.name) not in used
        ]
        if not pairs:
            raise SamplingError("no distractor pair left")
        d_shape, d_tex = pairs[int(scene.rng.integers(len(pairs)))]
        is_base = d_shape in base_shapes
        distractor = scene.spawn(d_shape, d_tex, fixed=is_base, role="distractor")
        self.setup_put(scene, base, [dragged], [distractor])
        self.prompt = "Put the {dragged_obj_1} into the {base_obj}."
        self.prompt_assets = {
            "dragged_obj_1": scene.object_asset(ObjectDraw(shape, texture, dragged.size)),
            "base_obj": scene.object_asset(ObjectDraw(base_shape, base_texture, base.size)),
        }
