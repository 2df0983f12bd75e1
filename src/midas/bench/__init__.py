"""midas.bench: a fast, pip-installable, VIMA-compatible tabletop benchmark in pybullet.

Importing this package registers one Gymnasium id per task, `midas/<task>-v0`, e.g.
`gymnasium.make("midas/visual_manipulation-v0", partition="L1", render_mode="rgb_array")`. It imports nothing
from the rest of midas but the contract (midas.contract, numpy only) and never imports torch or pybullet; the specs leave `max_episode_steps` unset because the
env truncates itself at VIMA's per-task limit (see `midas.bench.env`). Gymnasium's env checker is on."""

from __future__ import annotations

import gymnasium

from midas.contract import TASK_NAMES

for _task in TASK_NAMES:
    _id = f"midas/{_task}-v0"
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point="midas.bench.env:MidasEnv", kwargs={"task": _task})


def make_env(task: str, partition: str = "L1", **kwargs):
    """Shortcut for `midas.bench.env.make_env` that keeps `import midas.bench` free of pybullet."""
    from midas.bench.env import make_env as _make

    return _make(task, partition, **kwargs)
