"""The episode rules VIMA-Bench's tasks share, stated once (docs/benchmark.md "Task rules, side by side").

Two facts of the original shape every task's `check`:
- A goal, once met at the end of a step, stays met (the original removes it from its goal list): `Latch`.
- Its distractor rule: a distractor within eps of a goal's target, or a goal object within eps of a distractor,
  fails the episode (`distractor_conflict`). Goal objects count even after their goal was met.

`check` is called once after every action (base.Task), so a task may keep such progress in itself; its verdict
is then a deterministic function of the episode's states, step by step."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from midas.bench.constants import ROT_EPS
from midas.bench.tasks.base import rotation_error
from midas.bench.world import World, WorldObject


def near(world: World, obj: WorldObject, xy: Sequence[float], eps: float) -> bool:
    return bool(np.linalg.norm(world.xy(obj.body_id) - np.asarray(xy, np.float64)[:2]) <= eps)


def distractor_conflict(
    world: World,
    goal_objects: Iterable[WorldObject],
    targets: Iterable[Sequence[float]],
    distractors: Iterable[WorldObject],
    eps: float,
    turned_alike: bool = False,
) -> bool:
    """The original's distractor rule: some distractor within `eps` of a target xy, or some goal object within
    `eps` of a distractor. With `turned_alike` (the rotation tasks, whose goals check yaw) a goal object near a
    distractor only counts when its yaw also matches the distractor's within 15° modulo its symmetry.

    Why the distractor's own yaw never counts: the original's pose match does compare yaws, but it registers every
    distractor (and rearrange's goal objects) with symmetry 0, which skips the yaw test. A version that compared the
    distractor's yaw with the target's made twin T3 episodes disagree (docs/benchmark.md "Twin episodes")."""
    goal_objects, targets, distractors = list(goal_objects), list(targets), list(distractors)
    for d in distractors:
        if any(near(world, d, xy, eps) for xy in targets):
            return True
        d_xy = world.xy(d.body_id)
        for o in goal_objects:
            if not near(world, o, d_xy, eps):
                continue
            if not turned_alike:
                return True
            error = rotation_error(world.pose(o.body_id)[1], world.pose(d.body_id)[1], o.shape.symmetry)
            if error <= ROT_EPS:
                return True
    return False


class Latch:
    """Which of `n` goals have been met at the end of some step; a met goal stays met."""

    def __init__(self, n: int) -> None:
        self.met = [False] * n

    def update(self, now: Iterable[bool]) -> None:
        self.met = [was or bool(is_met) for was, is_met in zip(self.met, now)]

    @property
    def all(self) -> bool:
        return all(self.met)

    def pending(self, items: Sequence) -> list:
        """The items whose goals are not met yet (the original checks only these for leaving the workspace)."""
        return [item for item, done in zip(items, self.met) if not done]


__all__ = ["Latch", "distractor_conflict", "near"]
