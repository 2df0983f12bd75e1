"""The paper's four new one-shot imitation tasks (T18-T21, midas-paper.tex Appendix D) share one generator.

Prompt (all four): "Follow this motion for {dragged_obj}: {frame_1}, {frame_2}, {frame_3}." The frames are a
three-frame video of the target object doing two sub-motions; the target starts where {frame_1} shows it. A
distractor stands at the workspace centre, and another one - a different shape/texture pair - at the centre of
every frame, so the frames cannot be matched to the workspace by the distractor (as in T10).

Sub-motions, and the rules chosen by analogy with T3 and T10 (the paper states none):
- move: to a free spot at least 0.2 m (2 x eps) from where the target is, so "moved" and "not moved" never
  both hold; reached within 0.1 m (T10's eps).
- rotate: in place by A ∈ {30, 60, 90, 120, 150}° clockwise seen from above (yaw - A), as in T3; reached within
  0.1 m and 15°. The rotation tasks use asymmetric shapes only, and check yaw in every state, so rotating before
  moving (or during the move) fails.
- stack: onto the workspace distractor at the centre; reached when the target's xy is within 0.1 m of the
  centre (T11 matches stacks in xy only).
Strict (T10): each step must reach the next frame's state; 2 steps for the oracle, + 2 for agents."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.tasks.base import ObjectDraw, SamplingError, Scene
from midas.bench.tasks.imitation import CENTRE, StrictSequenceTask, Target, centre_distractor

ROTATE_ANGLES = (30, 60, 90, 120, 150)
MIN_MOVE = 0.2
MOVE_TRIES = 50


class DemoMotionTask(StrictSequenceTask):
    """A target does `motions` (a pair of "move" / "rotate" / "stack") in the prompt video; the agent repeats it."""

    motions: ClassVar[tuple[str, str]]
    oracle_max_steps = 2
    default_sets = {
        "dragged_shapes": S.DEFAULT_DRAGGED, "distractor_shapes": S.DEFAULT_DRAGGED, "dragged_textures": X.BASE_ORDER,
    }  # fmt: skip

    def reset(self, scene: Scene) -> None:
        textures, d_shapes = self.textures("dragged_textures"), self.shapes("distractor_shapes")
        shape, texture = scene.choice(self.shapes("dragged_shapes")), scene.choice(textures)
        used = ((shape.name, texture.name),)
        ws_shape, ws_tex, ws_size = centre_distractor(scene, d_shapes, textures, exclude=used)
        scene.reserve(CENTRE, ws_size)
        self.distractor = scene.spawn(ws_shape, ws_tex, size=ws_size, xy=CENTRE, fixed=False, role="distractor")
        self.target = scene.spawn(shape, texture, fixed=False, role="dragged")
        pos, yaw = scene.world.pose(self.target.body_id)
        used += ((ws_shape.name, ws_tex.name),)
        f_shape, f_tex, f_size = centre_distractor(scene, d_shapes, textures, exclude=used)
        frame_distractor = ObjectDraw(f_shape, f_tex, f_size, CENTRE, scene.yaw())

        checks_yaw = "rotate" in self.motions
        xy, z = (float(pos[0]), float(pos[1])), None
        poses = [(xy, yaw, z)]
        for motion in self.motions:
            if motion == "move":
                xy, z = self._move_goal(scene, xy), None
            elif motion == "rotate":
                yaw = yaw - np.deg2rad(int(scene.choice(ROTATE_ANGLES)))
            else:  # stack: onto the centre distractor (in the frames, onto the frames' own distractor)
                xy, z = CENTRE, float(f_shape.drawn_size(f_size)[2] + shape.drawn_size(self.target.size)[2] / 2)
            poses.append((xy, yaw, z))
        states = [(Target(self.target, p, y if checks_yaw else None),) for p, y, _ in poses]
        self.set_sequence(states[0], states[1:])
        self.prompt = "Follow this motion for {dragged_obj}: {frame_1}, {frame_2}, {frame_3}."
        self.prompt_assets = {"dragged_obj": scene.object_asset(ObjectDraw(shape, texture, self.target.size))}
        for i, (p, y, zz) in enumerate(poses, start=1):
            self.prompt_assets[f"frame_{i}"] = scene.scene_asset(
                [ObjectDraw(shape, texture, self.target.size, p, y, z=zz), frame_distractor]
            )

    def _move_goal(self, scene: Scene, current: tuple[float, float]) -> tuple[float, float]:
        for _ in range(MOVE_TRIES):
            xy = scene.sample_xy(self.target.size, reserve=False)
            if np.hypot(xy[0] - current[0], xy[1] - current[1]) >= MIN_MOVE:
                scene.reserve(xy, self.target.size)
                return xy
        raise SamplingError("no free spot far enough from the target for a move")
