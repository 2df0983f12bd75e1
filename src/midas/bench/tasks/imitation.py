"""What the one-shot video-imitation tasks share (T10, T11 and the paper's T18-T21): a demonstration is a list of
goal states, and the agent must reproduce them in order, one per step.

VIMA calls these tasks strict: every step must complete the next goal, otherwise the episode fails. A task here
only sees states, never actions, so "a step" is read from the state: a check that finds the next goal reached
advances the sequence; one that finds the tracked objects still where the last reached goal (or the start) put
them is a step that changed nothing; anything else - a later goal reached early, an object moved somewhere the
demonstration never went, a wrong rotation - is a failure. Checks are therefore idempotent (calling `check`
twice on one state gives the same answer), which VIMA's `check` also is."""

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


class StrictSequenceTask(Task):
    """Reach `self.goals` in order, one per step; `self.start` is the state the episode begins in.

    Subclasses set both in `reset`. The oracle moves, for the next goal, the first object not yet where the goal
    wants it (one pick-and-place per goal, since every goal of these tasks changes a single object)."""

    def set_sequence(self, start: State, goals: list[State]) -> None:
        self.start, self.goals = start, goals
        self.stage = 0
        self.failed = False

    def reached(self) -> State:
        return self.goals[self.stage - 1] if self.stage else self.start

    @staticmethod
    def state_met(world: World, state: State, eps: float) -> bool:
        return all(t.met(world, eps) for t in state)

    def check(self, scene: Scene) -> tuple[bool, bool]:
        world = scene.world
        if self.failed or any(not in_workspace(world.xy(t.obj.body_id)) for t in self.start):
            self.failed = True
            return False, True
        if self.stage < len(self.goals) and self.state_met(world, self.goals[self.stage], self.pos_eps):
            self.stage += 1
        elif not self.state_met(world, self.reached(), self.pos_eps):
            self.failed = True
            return False, True
        return self.stage == len(self.goals), False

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
