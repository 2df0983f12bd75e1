"""What a policy moves at each step of an episode, by the moved object's role: where a multi-step task's failures
start.

Why: the memory tasks are where the full-suite policy fails (docs/results.md), but a failed episode does not say
whether the policy forgot something or never got the first step right. This script runs a checkpoint on the
evaluation seeds and, after every step, names the role ("dragged", "neighbor", "distractor", ...) of the movable
object that moved most (over 1 cm; "nothing" when none did; a distractor of the dragged object's shape, T6/T8's
adjective twin, is named apart), and how the step ended the episode (success, task failure, step limit, ...; "-"
when it went on).

    python benchmarks/pick_roles.py checkpoints/midas-2M-full --tasks T16,T17 --level L1 --episodes-per-task 60
    python benchmarks/pick_roles.py checkpoints/midas-2M-full --tasks T8 --level L4 --episodes-per-task 100
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import numpy as np

from benchmarks.common import add_checkpoint, add_episodes_per_task, add_level, add_tasks, policy_episodes, task_names

MOVED_M = 0.01


def movable_xy(world) -> dict[int, np.ndarray]:
    """body -> xy of every movable object now: what `moved_role` compares a step's end against."""
    return {body: world.xy(body).copy() for body, obj in world.objects.items() if not obj.fixed}


TWIN = "distractor of the dragged's shape"


def role_of(world, body: int) -> str:
    """The object's role, with a distractor of a dragged object's shape named apart (TWIN): on T6/T8 that is the
    adjective's confusion twin, so a pick of it is the adjective misread, a pick of another distractor the noun."""
    obj = world.objects[body]
    dragged = {o.shape.name for o in world.objects.values() if o.role == "dragged"}
    if obj.role == "distractor" and obj.shape.name in dragged:
        return TWIN
    return obj.role or "?"


def moved_role(world, before: dict[int, np.ndarray]) -> str:
    """The role (`role_of`) of the movable object displaced most since `before` (body -> xy), or "nothing" under
    MOVED_M."""
    shifts = {body: float(np.linalg.norm(world.xy(body) - xy)) for body, xy in before.items()}
    body = max(shifts, key=shifts.get, default=None)
    return "nothing" if body is None or shifts[body] < MOVED_M else role_of(world, body)


def run(checkpoint: str, task: str, level: str, episodes: int) -> dict[int, collections.Counter]:
    """{step: Counter((moved role, how the step ended the episode or "-"))} over the first `episodes` evaluation
    seeds; a step the policy did not take (no action) moved "nothing"."""
    steps: dict[int, collections.Counter] = collections.defaultdict(collections.Counter)
    for episode in policy_episodes(checkpoint, task, level, episodes):
        world = episode.env.unwrapped.scene.world
        before = movable_xy(world)
        for k, ended in episode.steps():
            steps[k][(moved_role(world, before), ended[0] if ended else "-")] += 1
            before = movable_xy(world)
    return steps


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_checkpoint(p)
    add_tasks(p, "T16,T17")
    add_level(p)
    add_episodes_per_task(p, 60)
    return p


def main() -> None:
    args = parser().parse_args()
    for task in task_names(args.tasks):
        t0 = time.perf_counter()
        steps = run(args.checkpoint, task, args.level, args.episodes_per_task)
        print(f"\n{args.level} {task}, {args.episodes_per_task} episodes, {time.perf_counter() - t0:.0f} s")
        print("| step | moved | ended | episodes |\n|---|---|---|---|")
        for k in sorted(steps):
            for (role, end), n in sorted(steps[k].items(), key=lambda kv: -kv[1]):
                print(f"| {k} | {role} | {end} | {n} |")


if __name__ == "__main__":
    main()
