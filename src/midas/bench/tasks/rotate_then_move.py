"""T19 Rotate then Move (midas-paper.tex Appendix D).

Prompt: "Follow this motion for {dragged_obj}: {frame_1}, {frame_2}, {frame_3}."

The video shows the target first doing "rotate", then "move"; goals and tolerances are in
midas.bench.tasks.motion_demo."""

from __future__ import annotations

from midas.bench.assets import shapes as S
from midas.bench.tasks.motion_demo import DemoMotionTask


class RotateThenMove(DemoMotionTask):
    name = "rotate_then_move"
    motions = ("rotate", "move")
    default_sets = {**DemoMotionTask.default_sets, "dragged_shapes": S.ROTATION_SHAPES}
