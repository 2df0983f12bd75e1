"""T21 Stack then Move (midas-paper.tex Appendix D).

Prompt: "Follow this motion for {dragged_obj}: {frame_1}, {frame_2}, {frame_3}."

The video shows the target first doing "stack", then "move"; goals and tolerances are in
midas.bench.tasks.motion_demo."""

from __future__ import annotations

from midas.bench.tasks.motion_demo import DemoMotionTask


class StackThenMove(DemoMotionTask):
    name = "stack_then_move"
    motions = ("stack", "move")
