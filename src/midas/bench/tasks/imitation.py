"""What the one-shot video-imitation tasks share (T10, T11 and the paper's T18-T21): a demonstration is a list of
goal states, and the agent must reproduce them in order, one per step.

VIMA calls these tasks strict, and its rule is per step: after every step the next goal is checked, and a step
that does not complete it - whatever it did, moving nothing included - fails the episode. A goal is judged on
the objects it changes (T11: the piece moved onto its pile, in xy only; the other pieces are free), as the
original judges only the goal's own object; a goal's objects leaving the workspace before it is met is a failure
too. `check` is called once after every action (base.Task), so each call is one step; the verdict is a
deterministic function of the episode's states (docs/benchmark.md "Task rules, side by side")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from midas.bench.constants import WORKSPACE_CENTER
from midas.bench.tasks.base import (
    ROT_EPS,
    Action,
    SamplingError,
    Scene,
    Task,
    in_workspace,
    pick_place_action,
    rotation_error,
    wrap_angle,
)  # fmt: skip
from midas.bench.world import World, WorldObject


@dataclass(frozen=True)
class Target:
    """Where one object must be in a goal state: xy within the task's eps, and yaw within 15° when `yaw` is set."""

    obj: WorldObject
    xy: tuple[float, float]
    yaw: float | None = None

    def met(self, world: World, eps: float) -> bool:
        pos, yaw = world.pose(self.obj.body_id)
        if np.hypot(pos[0] - self.xy[0], pos[1] - self.xy[1]) > eps:
            return False
        return self.yaw is None or rotation_error(yaw, self.yaw, self.obj.shape.symmetry) <= ROT_EPS


State = tuple[Target, ...]


def _kept(target: Target, state: State) -> bool:
    """Whether `state` already wants `target`'s object where `target` does (so the goal does not change it)."""
    return any(t.obj is target.obj and np.allclose(t.xy, target.xy) and t.yaw == target.yaw for t in state)


class StrictSequenceTask(Task):
    """Reach `self.goals` in order, one per step; `self.start` is the state the episode begins in.

    Subclasses set both in `reset`. The oracle moves, for the next goal, the first object not yet where the goal
    wants it (one pick-and-place per goal, since every goal of these tasks changes a single object)."""

    def set_sequence(self, start: State, goals: list[State]) -> None:
        self.start, self.goals = start, goals
        self.stage = 0
        self.failed = False
        # Per goal, the targets it changes against the state before it: what the original checks for that step.
        before = [start, *goals[:-1]]
        self.changes = [tuple(t for t in goal if not _kept(t, prev)) or goal for prev, goal in zip(before, goals)]

    def check(self, scene: Scene) -> tuple[bool, bool]:
        world = scene.world
        if self.failed:
            return False, True
        if self.stage == len(self.goals):
            return True, False
        advanced = all(t.met(world, self.pos_eps) for t in self.changes[self.stage])
        self.stage += advanced
        if self.stage == len(self.goals):
            return True, False
        pending = {t.obj.body_id for goal in self.changes[self.stage :] for t in goal}
        self.failed = not advanced or any(not in_workspace(world.xy(body)) for body in pending)
        return False, self.failed

    def oracle(self, scene: Scene) -> Action | None:
        if self.stage >= len(self.goals):
            return None
        world = scene.world
        for t in self.goals[self.stage]:
            if not t.met(world, self.pos_eps * 0.5):
                _, yaw = world.pose(t.obj.body_id)
                delta = 0.0 if t.yaw is None else wrap_angle(t.yaw - yaw)
                return pick_place_action(world, t.obj.body_id, t.xy, delta)
        return None


def centre_distractor(scene: Scene, shapes: list, textures: list, exclude: tuple = ()) -> tuple:
    """A (shape, texture, size) for an object at the workspace centre, avoiding the (shape, texture) pairs in
    `exclude`: the workspace distractor of T10/T18-T21, and separately the one their prompt frames show."""
    pairs = [(s, t) for s in shapes for t in textures if (s.name, t.name) not in exclude]
    if not pairs:
        raise SamplingError("no (shape, texture) pair left for a centre distractor")
    shape, texture = pairs[int(scene.rng.integers(len(pairs)))]
    return shape, texture, shape.sample_size(scene.rng)


CENTRE = (float(WORKSPACE_CENTER[0]), float(WORKSPACE_CENTER[1]))

__all__ = ["CENTRE", "State", "StrictSequenceTask", "Target", "centre_distractor"]
