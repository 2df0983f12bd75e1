"""T4 rearrange: "Rearrange to this {scene}." (spec/vima-bench.md §2).

1-3 dragged objects (p = 0.4/0.4/0.2) must reach the goal layout the scene image shows; with one dragged object
there is one distractor, which half of the time ("conflict") is parked on a goal spot so that the oracle must
first move it away — an oracle-only goal that does not count toward success.

Rules (the original's): a dragged object within eps of its goal at the end of a step has met it for good; when
all are met, the distractor rule decides (`rules.distractor_conflict`: a distractor within eps of a goal spot, or
a dragged object within eps of a distractor, is a failure; otherwise success). Before that, a dragged object
whose goal is not met leaving the workspace is a failure."""

from __future__ import annotations

import numpy as np

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.tasks.base import Action, ObjectDraw, Scene, Task, in_workspace, pick_place_action, symmetric_delta
from midas.bench.tasks.rules import Latch, distractor_conflict

CONFLICT_RATE = 0.5


class Rearrange(Task):
    name = "rearrange"
    oracle_max_steps = 5
    default_sets = {"dragged_shapes": S.DEFAULT_DRAGGED, "dragged_textures": X.BASE_ORDER}

    def spawn_rearrangement(self, scene: Scene) -> None:
        n = int(scene.rng.choice([1, 2, 3], p=[0.4, 0.4, 0.2]))
        shapes, textures = self.shapes("dragged_shapes"), self.textures("dragged_textures")
        specs = []
        for _ in range(n):
            shape = scene.choice(shapes)
            specs.append((shape, scene.choice(textures), shape.sample_size(scene.rng)))
        # Goal layout first, then starts that keep clear of every goal spot (so moves never collide).
        self.goals = []
        for _, _, size in specs:
            self.goals.append((np.array(scene.sample_xy(size)), scene.yaw()))
        self.dragged = [scene.spawn(shape, tex, size=size, fixed=False, role="dragged") for shape, tex, size in specs]
        self.distractors = []
        self.conflict = False
        if n == 1:
            # VIMA draws this distractor's texture from all 49 base textures at every level (§11.5).
            tex = scene.choice([X.get_texture(t) for t in X.BASE_ORDER])
            shape = scene.choice(shapes)
            size = shape.sample_size(scene.rng)
            self.conflict = bool(scene.rng.random() < CONFLICT_RATE)
            if self.conflict:
                goal_xy = self.goals[0][0]
                d = scene.spawn(
                    shape, tex, size=size, xy=(float(goal_xy[0]), float(goal_xy[1])), fixed=False, role="distractor"
                )
            else:
                d = scene.spawn(shape, tex, size=size, fixed=False, role="distractor")
            self.distractors.append(d)
        self.scene_image = scene.scene_asset(
            [
                ObjectDraw(o.shape, o.texture, o.size, (float(g[0]), float(g[1])), yaw)
                for o, (g, yaw) in zip(self.dragged, self.goals)
            ]
        )

    def reset(self, scene: Scene) -> None:
        self.spawn_rearrangement(scene)
        self.prompt = "Rearrange to this {scene}."
        self.prompt_assets = {"scene": self.scene_image}

    def _park_xy(self, scene: Scene, obj) -> np.ndarray:
        """A free spot for a displaced distractor, away from every goal and object (oracle-only move)."""
        saved = scene.occupied
        scene.occupied = [(float(g[0]), float(g[1]), 0.12) for g, _ in self.goals] + [
            (*scene.world.xy(o.body_id), 0.1) for o in self.dragged
        ]
        try:
            return np.array(scene.sample_xy(obj.size, reserve=False))
        finally:
            scene.occupied = saved

    def rearrange_oracle(self, scene: Scene) -> Action | None:
        world = scene.world
        for d in self.distractors:
            if any(self.within(world, d, g, self.pos_eps) for g, _ in self.goals):
                return pick_place_action(world, d.body_id, self._park_xy(scene, d))
        for obj, (goal, goal_yaw) in zip(self.dragged, self.goals):
            if not self.within(world, obj, goal, self.pos_eps * 0.5):
                _, yaw = world.pose(obj.body_id)
                return pick_place_action(
                    world, obj.body_id, goal, symmetric_delta(goal_yaw - yaw, obj.shape.symmetry or 2 * np.pi)
                )
        return None

    def oracle(self, scene: Scene) -> Action | None:
        return self.rearrange_oracle(scene)

    def start_progress(self) -> None:
        self.placed = Latch(len(self.dragged))

    def update_placed(self, scene: Scene) -> bool:
        """Latch the rearrange goals met now; whether all are met."""
        world = scene.world
        self.placed.update(self.within(world, o, g, self.pos_eps) for o, (g, _) in zip(self.dragged, self.goals))
        return self.placed.all

    def verdict(self, scene: Scene, targets: list) -> tuple[bool, bool]:
        """(success, failure) once every goal is met: the distractor rule over `targets` decides."""
        conflict = distractor_conflict(scene.world, self.dragged, targets, self.distractors, self.pos_eps)
        return not conflict, conflict

    def check(self, scene: Scene) -> tuple[bool, bool]:
        if self.update_placed(scene):
            return self.verdict(scene, [g for g, _ in self.goals])
        world = scene.world
        return False, any(not in_workspace(world.xy(o.body_id)) for o in self.placed.pending(self.dragged))
