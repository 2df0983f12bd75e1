"""T17 pick_in_order_then_restore: "Put {dragged_obj} into {base_obj_1} then {base_obj_2}. Finally restore it into
its original container." (spec/vima-bench.md §2).

Six containers of one shape (each its own texture) on a 2 × 3 grid; the object starts in one, must visit two
target containers in order and return to where it started — "original container" is never shown, so the agent
has to remember it. Rules (the original's): goals are met in order, one per step; the object in the second target
before the first is a failure, and so is the object leaving the workspace. Any other container (an unnamed one,
or the start container early) ends nothing: the episode goes on."""

from __future__ import annotations

import numpy as np

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.tasks.base import Action, ObjectDraw, SamplingError, Scene, Task, in_workspace, pick_place_action
from midas.bench.tasks.novel_adj import without_block
from midas.bench.world import World, WorldObject

GRID = tuple((x, y) for x in (0.375, 0.625) for y in (-0.25, 0.0, 0.25))
DROP_GAP = 0.005  # the object starts this far above its container and settles in at reset


def quarter_turns(scene: Scene) -> float:
    """A random multiple of 90°: a frame turned 45° would reach into the next cell (0.25 m apart)."""
    return float(scene.rng.integers(4)) * np.pi / 2


class PickInOrderThenRestore(Task):
    name = "pick_in_order_then_restore"
    oracle_max_steps = 4
    pos_eps = 0.05
    default_sets = {
        "dragged_shapes": without_block(S.DEFAULT_DRAGGED),
        "base_shapes": tuple(n for n in S.DEFAULT_BASE if n != "pan"),
        "dragged_textures": X.DEFAULT_DRAGGED,
        "base_textures": X.DEFAULT_BASE,
    }

    def reset(self, scene: Scene) -> None:
        base_shape = scene.choice(self.shapes("base_shapes"))
        base_tex = self.textures("base_textures")
        if len(base_tex) < len(GRID):
            raise SamplingError("T17 needs a different texture for each of its six containers")
        size = base_shape.sample_size(scene.rng)
        picks = scene.rng.choice(len(base_tex), size=len(GRID), replace=False)
        cells = [(xy, base_tex[int(k)], quarter_turns(scene)) for xy, k in zip(GRID, picks)]
        start, first, second, *others = (cells[int(k)] for k in scene.rng.permutation(len(GRID)))
        shape, texture = scene.choice(self.shapes("dragged_shapes")), scene.choice(self.textures("dragged_textures"))
        obj_size = shape.sample_size(scene.rng)
        # The original's spawn order, which is the order of the policy's object slots (`obj_id_to_info`): the
        # object, its start container, the two targets in order, then the others. The object is spawned first at its
        # cell and dropped in once its container stands (the drop height is the container's top).
        self.obj = scene.world.spawn(shape, texture, obj_size, start[0], scene.yaw(), role="dragged")
        self.containers = [
            scene.spawn(base_shape, tex, fixed=True, role="base", size=size, xy=xy, yaw=yaw)
            for xy, tex, yaw in (start, first, second, *others)
        ]
        start, first, second, *others = self.containers
        self.goals = [first, second, start]  # visit order; the last is the restore goal
        self.empty = others
        self.stage = 0
        top = scene.world.aabb(start.body_id)[1][2]
        pos, yaw = scene.world.pose(self.obj.body_id)
        scene.world.set_pose(
            self.obj.body_id, (pos[0], pos[1], top + shape.drawn_size(obj_size)[2] / 2 + DROP_GAP), yaw
        )
        # The original spawns the object at half its nominal height in a container or frame, at twice it over a bowl
        # or pallet; its first observation shows it there (`WorldObject.shown_bottom`).
        origin = obj_size[2] * (2.0 if base_shape.name in ("bowl", "pallet") else 0.5)
        self.obj.shown_bottom = shape.placed_bottom(obj_size, float(origin))
        self.prompt = (
            "Put {dragged_obj} into {base_obj_1} then {base_obj_2}. Finally restore it into its original container."
        )
        self.prompt_assets = {
            "dragged_obj": scene.object_asset(ObjectDraw(shape, texture, obj_size)),
            "base_obj_1": scene.object_asset(ObjectDraw(base_shape, first.texture, size)),
            "base_obj_2": scene.object_asset(ObjectDraw(base_shape, second.texture, size)),
        }

    def oracle(self, scene: Scene) -> Action | None:
        if self.stage >= len(self.goals):
            return None
        return pick_place_action(scene.world, self.obj.body_id, scene.world.xy(self.goals[self.stage].body_id))

    def check(self, scene: Scene) -> tuple[bool, bool]:
        """The next goal, when the object is in its container, is met (at most one per step). Then the only
        order failure the original can see: the object in a later target container than the next one (being in
        the start container is never counted as early, whatever the stage)."""
        world = scene.world
        if self.stage < len(self.goals) and self._in(world, self.goals[self.stage]):
            self.stage += 1
        later_targets = self.goals[self.stage + 1 : -1]
        if any(self._in(world, c) for c in later_targets):
            return False, True
        if self.stage == len(self.goals):
            return True, False
        return False, not in_workspace(world.xy(self.obj.body_id))

    def _in(self, world: World, container: WorldObject) -> bool:
        return self.within(world, self.obj, world.xy(container.body_id), self.pos_eps)
