"""Run episodes of one task with the oracle or a random policy: the benchmark's own sanity check and timer."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from midas.bench.env import MidasEnv
from midas.bench.video import Recorder
from midas.bench.world import yaw_quat


@dataclass
class EpisodeResult:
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


def random_action(env: MidasEnv, rng: np.random.Generator) -> dict:
    """Uniform positions in the workspace and a uniform place yaw: the floor every policy must beat."""
    low, high = env.action_space["pose0_position"].low, env.action_space["pose0_position"].high
    return {
        "pose0_position": rng.uniform(low, high).astype(np.float32),
        "pose0_rotation": np.array([0, 0, 0, 1], np.float32),
        "pose1_position": rng.uniform(low, high).astype(np.float32),
        "pose1_rotation": np.asarray(yaw_quat(rng.uniform(-np.pi, np.pi)), np.float32),
    }


def run_episode(
    env: MidasEnv, seed: int, policy: str = "oracle", record: bool = False, recorder: Recorder | None = None
) -> tuple[EpisodeResult, list[dict]]:
    """One episode until success, failure or the step limit (oracle max steps + 2). `record` returns every
    observation; a `recorder` is stepped through instead of the env, so its GIF shows each action's motion."""
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    frames = [obs] if record else []
    if recorder is not None:
        recorder.start(obs)
    rng = np.random.default_rng(seed)
    success = failure = False
    steps = 0
    reason = ""
    while True:
        action = env.oracle_action() if policy == "oracle" else random_action(env, rng)
        if action is None:
            reason = "oracle had nothing left to do"
            break
        obs, _, terminated, truncated, info = (recorder or env).step(action)
        steps += 1
        if record:
            frames.append(obs)
        success, failure = bool(info["success"]), bool(info["failure"])
        if terminated or truncated:
            reason = "success" if success else ("failure" if failure else "step limit")
            break
    seconds = time.perf_counter() - t0 - (recorder.take_overhead()[0] if recorder is not None else 0.0)  # sim only
    result = EpisodeResult(env.task_name, env.partition, seed, success, failure, steps, seconds, reason)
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
    env = MidasEnv(task, partition)
    results = []
    try:
        for k, seed in enumerate(seeds):
            recorder = Recorder(env) if video_dir is not None and k < videos else None
            result, _ = run_episode(env, seed, policy, recorder=recorder)
            if recorder is not None:
                path = Path(video_dir) / f"{env.task_name}_{partition}_{seed}.gif"
                recorder.write(
                    path,
                    env.prompt,
                    env.prompt_assets,
                    f"{partition} {env.task_name} seed {seed} ({policy})",
                    result.reason,
                )
            results.append(result)
            if on_result:
                on_result(result)
    finally:
        env.close()
    return results
