"""benchmarks/pick_roles.py names the role of what a step moved: the oracle's first T16 step moves the object the
prompt names ("dragged"), and a pick on empty table moves nothing."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np

from midas.bench import make_env

ROOT = Path(__file__).resolve().parents[1]


def _load():
    spec = importlib.util.spec_from_file_location("pick_roles", ROOT / "benchmarks" / "pick_roles.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["pick_roles"] = module
    spec.loader.exec_module(module)
    return module


pr = _load()


def _movable(world) -> dict[int, np.ndarray]:
    return {b: world.xy(b).copy() for b, o in world.objects.items() if not o.fixed}


def test_the_oracle_first_step_moves_the_dragged_object_and_an_empty_pick_moves_nothing() -> None:
    env = make_env("manipulate_old_neighbor", "L1")
    env.reset(seed=3)
    world = env.unwrapped.scene.world
    before = _movable(world)
    env.step(env.oracle_action())
    assert pr.moved_role(world, before) == "dragged"
    before = _movable(world)
    empty = {"pose0_position": np.array([0.3, 0.45]), "pose0_rotation": np.array([0.0, 0.0, 0.0, 1.0])}
    empty |= {"pose1_position": np.array([0.7, 0.45]), "pose1_rotation": np.array([0.0, 0.0, 0.0, 1.0])}
    env.step(empty)
    assert pr.moved_role(world, before) == "nothing"
    env.close()
