"""The benchmark's rollout primitives: how a step ends an episode, the random floor action, and `run_episode`.

There is one rollout rule in midas and it lives here: `Rollout.step` steps an env (or its video recorder) and says
whether that step ended the episode and how. `run_episode` (the benchmark's own sanity check and timer, `midas
bench run`, the gallery, the task tests) loops it over one env; the evaluator's lock-step jobs
(midas.evaluate.lockstep) step one `Rollout` per env of a batch, so both name outcomes, and count steps, the same
way. The random floor (`random_action`, seeded by `random_generator`) is likewise the one the evaluator's random
policy draws from, so `bench run --policy random` and `eval --policy random` play the same actions for a seed.

The env and the recorder are imported where they are used: the evaluator's random policy imports this module in
processes that never build an env."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from midas.contract import ACTION_HIGH, ACTION_LOW, EVAL_SEED_BASE

if TYPE_CHECKING:
    from midas.bench.env import MidasEnv
    from midas.bench.video import Recorder

RANDOM_STREAM = 0x52414E44  # mixed into each episode's seed so the random floor's draws are a stream of their own


@dataclass
class Rollout:
    """One episode being stepped. `recorder`, when given, is stepped instead of the env, so its GIF shows each
    action's motion; `step_limit` is the env's cap (oracle max steps + 2), checked here too for envs that do not
    truncate themselves."""

    env: Any
    step_limit: int
    recorder: Recorder | None = None
    steps: int = 0

    def step(self, action: dict) -> tuple[dict, tuple[str, str] | None]:
        """Step once; returns the observation and, when this step ended the episode, (outcome, reason)."""
        obs, _, terminated, truncated, info = (self.recorder or self.env).step(action)
        self.steps += 1
        if info.get("success"):
            return obs, ("success", "success")
        if info.get("failure"):
            return obs, ("task failure", "the task's failure condition fired")
        if truncated or self.steps >= self.step_limit:
            return obs, ("step limit", f"no success within {self.step_limit} steps")
        if terminated:
            return obs, ("terminated", "the env ended the episode without success or failure")
        return obs, None


NO_ACTION = ("no action", "the policy returned no action")


def random_generator(seed: int) -> np.random.Generator:
    """The random floor's generator for the episode with env seed `seed`: seeded by the episode alone, so its
    actions do not depend on how episodes are batched or spread over workers."""
    return np.random.default_rng([int(seed), RANDOM_STREAM])


def random_action(rng: np.random.Generator, low: Any = ACTION_LOW, high: Any = ACTION_HIGH) -> dict:
    """Uniform pick and place points in the (x, y) bounds and a uniform place yaw: the floor every policy must beat."""
    low, high = np.asarray(low, np.float64)[:2], np.asarray(high, np.float64)[:2]
    yaw = rng.uniform(-math.pi, math.pi)
    return {
        "pose0_position": rng.uniform(low, high).astype(np.float32),
        "pose0_rotation": np.array([0.0, 0.0, 0.0, 1.0], np.float32),
        "pose1_position": rng.uniform(low, high).astype(np.float32),
        "pose1_rotation": np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)], np.float32),
    }


@dataclass
class EpisodeResult:
    """One `run_episode`: `reason` is the outcome (success, task failure, step limit, terminated, no action)."""

    task: str
    partition: str
    seed: int
    success: bool
    failure: bool
    steps: int
    seconds: float
    reason: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


def run_episode(
    env: MidasEnv, seed: int, policy: str = "oracle", record: bool = False, recorder: Recorder | None = None
) -> tuple[EpisodeResult, list[dict]]:
    """One episode of the oracle (or the random floor) until it ends. `record` returns every observation; a
    `recorder` is stepped through instead of the env, so its GIF shows each action's motion."""
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    frames = [obs] if record else []
    if recorder is not None:
        recorder.start(obs)
    rng = random_generator(seed)
    rollout = Rollout(env, int(env.step_limit), recorder)
    ended = None
    while ended is None:
        action = env.oracle_action() if policy == "oracle" else random_action(rng)
        if action is None:
            ended = NO_ACTION
            continue
        obs, ended = rollout.step(action)
        if record:
            frames.append(obs)
    seconds = time.perf_counter() - t0 - (recorder.take_overhead()[0] if recorder is not None else 0.0)  # sim only
    outcome = ended[0]
    result = EpisodeResult(
        env.task_name, env.partition, seed, outcome == "success", outcome == "task failure", rollout.steps, seconds,
        outcome,
    )  # fmt: skip
    return result, frames


def run_many(
    task: str,
    partition: str,
    seeds: Iterable[int],
    policy: str = "oracle",
    video_dir: Path | None = None,
    videos: int = 1,
    on_result: Callable[[EpisodeResult], None] | None = None,
) -> list[EpisodeResult]:
    """`run_episode` over `seeds` on one env, with GIFs of the first `videos` episodes in `video_dir`."""
    from midas.bench.env import MidasEnv
    from midas.bench.video import Recorder

    env = MidasEnv(task, partition)
    results = []
    try:
        for k, seed in enumerate(seeds):
            recorder = Recorder(env) if video_dir is not None and k < videos else None
            result, _ = run_episode(env, seed, policy, recorder=recorder)
            if recorder is not None:
                path = Path(video_dir) / f"{env.task_name}_{partition}_{seed}.gif"
                title = f"{partition} {env.task_name} seed {seed} ({policy})"
                recorder.write(path, env.prompt, env.prompt_assets, title, result.reason)
            results.append(result)
            if on_result:
                on_result(result)
    finally:
        env.close()
    return results


__all__ = [
    "EVAL_SEED_BASE",  # the first evaluation seed, re-exported for the task tests and benchmarks that run episodes
    "NO_ACTION",
    "EpisodeResult",
    "Rollout",
    "random_action",
    "random_generator",
    "run_episode",
    "run_many",
]
