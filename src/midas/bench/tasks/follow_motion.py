"""T10 follow_motion: "Follow this motion for {dragged_obj}: {frame_0} {frame_1} {frame_2}." (spec/vima-bench.md §2).

Five waypoints lie on a circle of radius 0.19 m around the workspace centre, where a distractor sits. The object
starts on one waypoint and the demonstration walks it twice to a neighbouring waypoint; the three frames show the
start and both moves. The frames show a separately sampled centre distractor (§11.5), so the agent cannot match
the frames to the workspace by the distractor. Strict: each step must reach the next waypoint (0.1 m)."""

from __future__ import annotations

import numpy as np

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.tasks.base import ObjectDraw, Scene
from midas.bench.tasks.imitation import CENTRE, StrictSequenceTask, Target, centre_distractor

N_WAYPOINTS = 5
RADIUS = 0.19
N_MOVES = 2


class FollowMotion(StrictSequenceTask):
    name = "follow_motion"
    # VIMA builds the task with 4 and lowers it to 2 at reset (§11.4); episode limits follow the reset value.
    oracle_max_steps = 4
    default_sets = {"dragged_shapes": S.DEFAULT_DRAGGED, "dragged_textures": X.BASE_ORDER}

    def reset(self, scene: Scene) -> None:
        self.max_steps = N_MOVES
        shapes, textures = self.shapes("dragged_shapes"), self.textures("dragged_textures")
        phase = float(scene.rng.uniform(0, 2 * np.pi))
        angles = phase + 2 * np.pi * np.arange(N_WAYPOINTS) / N_WAYPOINTS
        waypoints = [(CENTRE[0] + RADIUS * np.cos(a), CENTRE[1] + RADIUS * np.sin(a)) for a in angles]
        walk = [int(scene.rng.integers(N_WAYPOINTS))]
        for _ in range(N_MOVES):
            walk.append((walk[-1] + int(scene.choice((-1, 1)))) % N_WAYPOINTS)
        shape, texture = scene.choice(shapes), scene.choice(textures)
        d_shape, d_tex, d_size = centre_distractor(scene, shapes, textures, exclude=((shape.name, texture.name),))
        d_yaw, yaw = scene.yaw(), scene.yaw()
        # The mover first, then the distractor, as the original spawns them: the spawn order is the order of the
        # policy's object slots (`obj_id_to_info`).
        self.mover = scene.spawn(shape, texture, xy=waypoints[walk[0]], yaw=yaw, fixed=False, role="dragged")
        self.distractor = scene.spawn(d_shape, d_tex, size=d_size, xy=CENTRE, yaw=d_yaw, fixed=False, role="distractor")
        # The original spawns both with their origin at their full nominal height (not half, as elsewhere), and its
        # first observation shows them there (`WorldObject.shown_bottom`); its frames put them at the same height.
        for obj in (self.mover, self.distractor):
            obj.shown_bottom = obj.shape.placed_bottom(obj.size, float(obj.size[2]))
        path = [waypoints[k] for k in walk]
        self.set_sequence((Target(self.mover, path[0]),), [(Target(self.mover, xy),) for xy in path[1:]])
        # The frames' own centre distractor: drawn afresh, so it need not look like the workspace one.
        f_shape, f_tex, f_size = centre_distractor(scene, shapes, textures, exclude=((shape.name, texture.name),))
        # Its height is the workspace distractor's nominal one, as the original's frames have it.
        frame_distractor = ObjectDraw(
            f_shape, f_tex, f_size, CENTRE, scene.yaw(), z=f_shape.placed_centre(f_size, d_size[2])
        )
        self.prompt = "Follow this motion for {dragged_obj}: {frame_0} {frame_1} {frame_2}."
        self.prompt_assets = {"dragged_obj": scene.object_asset(ObjectDraw(shape, texture, self.mover.size))}
        mover_z = shape.placed_centre(self.mover.size, float(self.mover.size[2]))
        for i, xy in enumerate(path):
            self.prompt_assets[f"frame_{i}"] = scene.scene_asset(
                [ObjectDraw(shape, texture, self.mover.size, xy, yaw, z=mover_z), frame_distractor]
            )
