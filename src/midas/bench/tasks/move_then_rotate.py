"""T18 Move then Rotate (midas-paper.tex Appendix D).

Prompt: "Follow this motion for {dragged_obj}: {frame_1}, {frame_2}, {frame_3}."

The video shows the target first doing "move", then "rotate"; goals and tolerances are in
midas.bench.tasks.motion_demo."""

from __future__ import annotations

from midas.bench.assets import shapes as S
from midas.bench.tasks.motion_demo import DemoMotionTask


class MoveThenRotate(DemoMotionTask):
    name = "move_then_rotate"
    motions = ("move", "rotate")
    default_sets = {**DemoMotionTask.default_sets, "dragged_shapes": S.ROTATION_SHAPES}
