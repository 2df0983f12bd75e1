"""What a policy moves at each step of an episode, by the moved object's role: where a multi-step task's failures
start.

Why: the memory tasks are where the full-suite policy fails (docs/results.md), but a failed episode does not say
whether the policy forgot something or never got the first step right. This script runs a checkpoint on the
evaluation seeds and, after every step, names the role ("dragged", "neighbor", "distractor", ...) of the movable
object that moved most (over 1 cm; "nothing" when none did), and how the step ended the episode (success,
task failure, step limit, ...; "-" when it went on).

    python benchmarks/pick_roles.py --checkpoint checkpoints/midas-2M-full --tasks T16,T17 --level L1 --episodes 60
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np

from midas.bench import make_env
from midas.bench.runner import NO_ACTION, Rollout
from midas.bench.tasks import resolve_task
from midas.contract import EVAL_SEED_BASE
from midas.policy.inference import load_policy

MOVED_M = 0.01


def movable_xy(world) -> dict[int, np.ndarray]:
    """body -> xy of every movable object now: what `moved_role` compares a step's end against."""
    return {body: world.xy(body).copy() for body, obj in world.objects.items() if not obj.fixed}


def moved_role(world, before: dict[int, np.ndarray]) -> str:
    """The role of the movable object displaced most since `before` (body -> xy), or "nothing" under MOVED_M."""
    shifts = {body: float(np.linalg.norm(world.xy(body) - xy)) for body, xy in before.items()}
    body = max(shifts, key=shifts.get, default=None)
    return "nothing" if body is None or shifts[body] < MOVED_M else world.objects[body].role or "?"


def run(checkpoint: str, task: str, level: str, episodes: int) -> dict[int, collections.Counter]:
    """{step: Counter((moved role, how the step ended the episode or "-"))} over the first `episodes` evaluation
    seeds; episodes end by the benchmark's one rollout rule (`Rollout.step`)."""
    runner = load_policy(checkpoint)
    env = make_env(task, level)
    steps: dict[int, collections.Counter] = collections.defaultdict(collections.Counter)
    for i in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED_BASE + i)
        runner.reset(env.prompt, env.prompt_assets, env.meta_info)
        world, rollout, ended = env.unwrapped.scene.world, Rollout(env, int(env.step_limit)), None
        while ended is None:
            before = movable_xy(world)
            action = runner.act(obs)
            if action is None:
                steps[rollout.steps + 1][("nothing", NO_ACTION[0])] += 1
                break
            obs, ended = rollout.step(action)
            steps[rollout.steps][(moved_role(world, before), ended[0] if ended else "-")] += 1
    env.close()
    return steps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", default="checkpoints/midas-2M-full")
    p.add_argument("--tasks", default="T16,T17")
    p.add_argument("--level", default="L1")
    p.add_argument("--episodes", type=int, default=60)
    args = p.parse_args()
    for task in (resolve_task(t) for t in args.tasks.split(",")):
        t0 = time.perf_counter()
        steps = run(args.checkpoint, task, args.level, args.episodes)
        print(f"\n{args.level} {task}, {args.episodes} episodes, {time.perf_counter() - t0:.0f} s")
        print("| step | moved | ended | episodes |\n|---|---|---|---|")
        for k in sorted(steps):
            for (role, end), n in sorted(steps[k].items(), key=lambda kv: -kv[1]):
                print(f"| {k} | {role} | {end} | {n} |")


if __name__ == "__main__":
    main()
