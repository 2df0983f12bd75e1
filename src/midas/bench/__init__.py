"""midas.bench: a fast, pip-installable, VIMA-compatible tabletop benchmark in pybullet.

Importing this package registers one Gymnasium id per task, `midas/<task>-v0`, e.g.
`gymnasium.make("midas/visual_manipulation-v0", partition="L1", render_mode="rgb_array")`. It imports nothing
from the rest of midas and never imports torch or pybullet; the specs leave `max_episode_steps` unset because the
env truncates itself at VIMA's per-task limit (see `midas.bench.env`). Gymnasium's env checker is on."""

from __future__ import annotations

import gymnasium

_REGISTERED_TASKS = (
    "visual_manipulation", "scene_understanding", "rotate", "rearrange", "rearrange_then_restore", "novel_adj",
    "novel_noun", "novel_adj_and_noun", "twist", "follow_motion", "follow_order", "sweep_without_exceeding",
    "sweep_without_touching", "same_texture", "same_shape", "manipulate_old_neighbor", "pick_in_order_then_restore",
    "move_then_rotate", "rotate_then_move", "move_then_stack", "stack_then_move",
)  # fmt: skip

for _task in _REGISTERED_TASKS:
    _id = f"midas/{_task}-v0"
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point="midas.bench.env:MidasEnv", kwargs={"task": _task})


def make_env(task: str, partition: str = "L1", **kwargs):
    """Shortcut for `midas.bench.env.make_env` that keeps `import midas.bench` free of pybullet."""
    from midas.bench.env import make_env as _make

    return _make(task, partition, **kwargs)
