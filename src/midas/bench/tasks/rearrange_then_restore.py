"""T5 rearrange_then_restore: "Rearrange objects to this setup {scene} and then restore." (spec/vima-bench.md §2).

Generated like T4. After the scene's layout is reached, every dragged object must go back to where it started,
which the prompt never shows: the agent has to remember the first observation. Rules (the original's): each goal
met at the end of a step stays met; restore goals are checked from the step after the last rearrange goal is met,
so doing nothing (everything is at its start) never succeeds. With every restore goal met, the distractor rule
over all goal spots (layout and starts) decides; before that, a dragged object leaving the workspace fails."""

from __future__ import annotations

import numpy as np

from midas.bench.tasks.base import Action, Scene, in_workspace, pick_place_action, symmetric_delta
from midas.bench.tasks.rearrange import Rearrange
from midas.bench.tasks.rules import Latch


class RearrangeThenRestore(Rearrange):
    name = "rearrange_then_restore"
    oracle_max_steps = 8

    def reset(self, scene: Scene) -> None:
        self.spawn_rearrangement(scene)
        self.starts = [scene.world.pose(o.body_id) for o in self.dragged]
        self.restore_order = [int(k) for k in scene.rng.permutation(len(self.dragged))]
        self.prompt = "Rearrange objects to this setup {scene} and then restore."
        self.prompt_assets = {"scene": self.scene_image}

    def start_progress(self) -> None:
        super().start_progress()
        self.rearranged_once = False
        self.restored = Latch(len(self.dragged))

    def oracle(self, scene: Scene) -> Action | None:
        """Rearrange (moving a conflicting distractor off a goal first), then restore in a shuffled order. The
        parked distractor is never put back: success ends the episode as soon as the dragged objects are home."""
        if not self.rearranged_once:
            action = self.rearrange_oracle(scene)
            if action is not None:
                return action
        world = scene.world
        for k in self.restore_order:
            obj, (pos, start_yaw) = self.dragged[k], self.starts[k]
            if not self.within(world, obj, pos[:2], self.pos_eps * 0.5):
                _, yaw = world.pose(obj.body_id)
                turn = symmetric_delta(start_yaw - yaw, obj.shape.symmetry or 2 * np.pi)
                return pick_place_action(world, obj.body_id, pos[:2], turn)
        return None

    def check(self, scene: Scene) -> tuple[bool, bool]:
        world = scene.world
        if not self.rearranged_once:
            self.rearranged_once = self.update_placed(scene)
            return False, any(not in_workspace(world.xy(o.body_id)) for o in self.dragged)
        self.restored.update(
            self.within(world, o, pos[:2], self.pos_eps) for o, (pos, _) in zip(self.dragged, self.starts)
        )
        if self.restored.all:
            return self.verdict(scene, [g for g, _ in self.goals] + [pos[:2] for pos, _ in self.starts])
        return False, any(not in_workspace(world.xy(o.body_id)) for o in self.restored.pending(self.dragged))
