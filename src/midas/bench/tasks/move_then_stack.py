"""T20 Move then Stack (midas-paper.tex Appendix D).

Prompt: "Follow this motion for {dragged_obj}: {frame_1}, {frame_2}, {frame_3}."

The video shows the target first doing "move", then "stack"; goals and tolerances are in
midas.bench.tasks.motion_demo."""

from __future__ import annotations

from midas.bench.tasks.motion_demo import DemoMotionTask


class MoveThenStack(DemoMotionTask):
    name = "move_then_stack"
    motions = ("move", "stack")
