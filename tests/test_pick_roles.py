"""benchmarks/pick_roles.py names the role of what a step moved: the oracle's first T16 step moves the object the
prompt names ("dragged"), a pick on empty table moves nothing, and T8's adjective twin is told from its other
distractors."""

from __future__ import annotations

import numpy as np

import benchmarks.pick_roles as pr
from midas.bench import make_env


def test_the_oracle_first_step_moves_the_dragged_object_and_an_empty_pick_moves_nothing() -> None:
    env = make_env("manipulate_old_neighbor", "L1")
    env.reset(seed=3)
    world = env.unwrapped.scene.world
    before = pr.movable_xy(world)
    env.step(env.oracle_action())
    assert pr.moved_role(world, before) == "dragged"
    before = pr.movable_xy(world)
    empty = {"pose0_position": np.array([0.3, 0.45]), "pose0_rotation": np.array([0.0, 0.0, 0.0, 1.0])}
    empty |= {"pose1_position": np.array([0.7, 0.45]), "pose1_rotation": np.array([0.0, 0.0, 0.0, 1.0])}
    env.step(empty)
    assert pr.moved_role(world, before) == "nothing"
    env.close()


def test_t8s_adjective_twin_is_named_apart_from_its_other_distractors() -> None:
    env = make_env("novel_adj_and_noun", "L4")
    env.reset(seed=5)
    world = env.unwrapped.scene.world
    roles = sorted(pr.role_of(world, body) for body in world.objects)
    assert roles == sorted(["base", "dragged", pr.TWIN, "distractor", "distractor"])
    twin = next(body for body in world.objects if pr.role_of(world, body) == pr.TWIN)
    before = pr.movable_xy(world)
    action = env.oracle_action()
    env.step({**action, "pose0_position": world.xy(twin).astype(np.float32)})
    assert pr.moved_role(world, before) == pr.TWIN
    env.close()
