"""T9 twist: three before/after demonstrations define "twist" as a rotation by an unstated angle A, then "Now twist
all <TEXTURE NAME> objects." (spec/vima-bench.md §2).

A ∈ {30°, 60°, ..., 330°}; like T3 the rotation is clockwise seen from above (yaw - A), so the agent must read A
from the images alone - the angle never appears in the text. Of the 3 objects, 1 or 2 are targets: one texture,
different shapes. The others are distractors with other textures. Each demonstration shows one example object
(a target's shape in a texture other than the target texture) at a random spot of the central region, at yaw θ
and then θ - A. Success: every target within 0.05 m of where it started and within 15° of its start yaw - A."""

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
from midas.bench.tasks.rules import Latch, distractor_conflict

ANGLES = tuple(range(30, 331, 30))
N_OBJECTS = 3
N_DEMOS = 3
DEMO_REGION = ((0.5 - 0.0625, 0.5 + 0.0625), (-0.375, 0.375))


class Twist(Task):
    name = "twist"
    oracle_max_steps = 5
    pos_eps = 0.05
    default_sets = {"dragged_shapes": S.ROTATION_SHAPES, "dragged_textures": X.BASE_ORDER}

    def reset(self, scene: Scene) -> None:
        shapes, textures = self.shapes("dragged_shapes"), self.textures("dragged_textures")
        self.angle = int(scene.choice(ANGLES))
        # Targets have different shapes, so L3's single shape (letter R) always gives one target.
        n_targets = min(int(scene.rng.integers(1, 3)), len(shapes))
        target_tex = scene.choice(textures)
        target_shapes: list = []
        for _ in range(n_targets):
            target_shapes.append(scene.choice(shapes, exclude=target_shapes))
        self.targets = [scene.spawn(s, target_tex, fixed=False, role="dragged") for s in target_shapes]
        self.distractors = [
            scene.spawn(
                scene.choice(shapes), scene.choice(textures, exclude=[target_tex]), fixed=False, role="distractor"
            )
            for _ in range(N_OBJECTS - n_targets)
        ]
        self.goals = []
        for t in self.targets:
            pos, yaw = scene.world.pose(t.body_id)
            self.goals.append((pos[:2].copy(), wrap_angle(yaw - np.deg2rad(self.angle))))
        # Demonstrations: a target's shape, another texture, a random central spot; before at θ, after at θ - A.
        self.prompt_assets = {}
        sentences = []
        for k in range(1, N_DEMOS + 1):
            shape = scene.choice(target_shapes)
            texture = scene.choice(textures, exclude=[target_tex])
            size = shape.sample_size(scene.rng)
            (x0, x1), (y0, y1) = DEMO_REGION
            xy = (float(scene.rng.uniform(x0, x1)), float(scene.rng.uniform(y0, y1)))
            theta = scene.yaw()
            after = theta - np.deg2rad(self.angle)
            # The original puts the demonstration object's origin at z = 0: a kitting shape rests on the table there,
            # where its other scene pictures stand them half their height above it (Scene.scene_asset).
            z = shape.placed_centre(size, 0.0)
            self.prompt_assets[f"before_twist_{k}"] = scene.scene_asset(
                [ObjectDraw(shape, texture, size, xy, theta, z=z)]
            )
            self.prompt_assets[f"after_twist_{k}"] = scene.scene_asset(
                [ObjectDraw(shape, texture, size, xy, after, z=z)]
            )
            sentences.append(f"From {{before_twist_{k}}} to {{after_twist_{k}}}.")
        self.prompt = (
            '"Twist" is defined as rotating object a specific angle. For examples: '
            + " ".join(sentences)
            + f" Now twist all {target_tex.name} objects."
        )

    def _done(self, scene: Scene, k: int, eps: float) -> bool:
        world, target = scene.world, self.targets[k]
        xy, goal_yaw = self.goals[k]
        _, yaw = world.pose(target.body_id)
        return self.within(world, target, xy, eps) and rotation_error(yaw, goal_yaw, target.shape.symmetry) <= ROT_EPS

    def start_progress(self) -> None:
        self.twisted = Latch(len(self.targets))

    def oracle(self, scene: Scene) -> Action | None:
        world = scene.world
        for k, target in enumerate(self.targets):
            if not self._done(scene, k, self.pos_eps * 0.5):
                xy, goal_yaw = self.goals[k]
                _, yaw = world.pose(target.body_id)
                return pick_place_action(world, target.body_id, xy, wrap_angle(goal_yaw - yaw))
        return None

    def check(self, scene: Scene) -> tuple[bool, bool]:
        """The original's rules: a target's goal met at the end of a step stays met, all met is success; the
        distractor rule (as T3's, at eps 0.05) fails, and so does a target leaving the workspace before its goal
        is met."""
        world = scene.world
        self.twisted.update(self._done(scene, k, self.pos_eps) for k in range(len(self.targets)))
        goal_xys = [xy for xy, _ in self.goals]
        if distractor_conflict(world, self.targets, goal_xys, self.distractors, self.pos_eps, True):
            return False, True
        if self.twisted.all:
            return True, False
        return False, any(not in_workspace(world.xy(t.body_id)) for t in self.twisted.pending(self.targets))
