"""benchmarks/success_by_object.py groups episodes by the shape the prompt names: a T1 prompt names its dragged
object, a goal-scene prompt (T4) names none, and a run over the released checkpoint counts every episode once."""

from __future__ import annotations

from pathlib import Path

import benchmarks.success_by_object as sbo
from midas.bench import make_env
from midas.experiments.release import RELEASE_DIR

RELEASED = Path(__file__).resolve().parents[1] / RELEASE_DIR


def test_the_dragged_shape_is_the_one_the_prompt_names_and_a_goal_scene_names_none() -> None:
    env = make_env("visual_manipulation", "L1")
    env.reset(seed=5)
    shape = sbo.dragged_shapes(env.prompt_assets)
    assert shape == env.prompt_assets["dragged_obj_1"]["segm"]["obj_info"]["obj_name"]
    env.close()
    env = make_env("rearrange", "L1")
    env.reset(seed=5)
    assert sbo.dragged_shapes(env.prompt_assets) == "-"
    env.close()


def test_a_run_counts_each_episode_once_under_its_shape() -> None:
    stats = sbo.run(str(RELEASED), "visual_manipulation", "L1", 3)
    assert sum(n for _, n in stats.values()) == 3
    assert all(0 <= ok <= n for ok, n in stats.values())
    assert "-" not in stats
