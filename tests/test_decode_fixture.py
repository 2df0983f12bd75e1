"""The released checkpoint's decoded bins on a few real episodes, pinned: any change to tokens, positions, masks,
the KV cache or the bin loop that alters a single decision shows up here, not only in a success rate.

The fixture was recorded with the decoding code as it stood before decoding moved onto the model, and
re-recorded when the scenes took the original's camera scale and lighting (issue 21; the old fixture still
passes at 81836f1, so the decoding code itself did not change) and when objects took the original's sizes and
collision (issue 19, SCENE_VERSION 4; the previous fixture passes at ff9b7c6), and when the release was retrained on
those scenes (issue 14; the previous weights and fixture are at 33e8804), and when the release took the matched prompt
context (full_midas_pretrain_inject; the previous weights and fixture are at 94df6bf), and when RULES_VERSION 2 ended
T4 seed 10000000 at step 2 (the object put on its goal with the parked distractor still there fails; every bin
is unchanged, the third step is gone; the previous fixture passes at 22f8463), and when SCENE_VERSION 5 turned the
letter T, triangle, pentagon and star into the original's body frames (issue 34; the previous fixture passes at
294803b), and when SCENE_VERSION 6 gave textures the original's windows and layouts (the previous fixture passes
at d34e50c), and when the release was retrained on SCENE_VERSION 8 (the original's object order and T11 moves; the
previous weights and fixture are at 6f34333), and when SCENE_VERSION 9 drew the first observation as the original's
and stood T11's pieces unturned (only T11's episodes changed; the previous fixture passes at c2f7a5c), and when the
release was retrained on SCENE_VERSION 10 (the previous weights and fixture are at a0b1084).
`python tests/test_decode_fixture.py --write` rewrites it; do that only on purpose. Episodes run single-env and, the
evaluator's way, batched in lockstep (a finished env passes None); both must give the recorded bins."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from midas.experiments.release import RELEASE_DIR

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT = ROOT / RELEASE_DIR
FIXTURE = Path(__file__).resolve().parent / "fixtures" / "decode_bins.json"
EPISODES = [(task, seed) for task in ("T1", "T3", "T4", "T11") for seed in (10000000, 10000001)]
STEPS = 3

pytestmark = pytest.mark.skipif(not (CHECKPOINT / "model.safetensors").is_file(), reason="no released checkpoint")


def _envs():
    from midas.bench import make_env

    return [make_env(task, "L1") for task, _ in EPISODES]


def _record(action: dict[str, np.ndarray]) -> dict[str, list[float]]:
    return {k: np.asarray(v, np.float64).round(6).tolist() for k, v in sorted(action.items())}


def run_single(runner) -> list[dict]:
    """Each episode alone: up to STEPS steps, stopping where the env ends it."""
    out = []
    for env, (task, seed) in zip(_envs(), EPISODES):
        try:
            obs, _ = env.reset(seed=seed)
            runner.reset(env.prompt, env.prompt_assets, env.meta_info)
            bins, actions = [], []
            for _ in range(STEPS):
                action = runner.act(obs)
                bins.append(runner.last_tokens[0].tolist())
                actions.append(_record(action))
                obs, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    break
            out.append({"task": task, "seed": seed, "bins": bins, "actions": actions})
        finally:
            env.close()
    return out


def run_batched(runner) -> list[list[list[int]]]:
    """All episodes in one batch, in lockstep; per episode, the bins of the steps it was still running."""
    envs = _envs()
    try:
        observations = [env.reset(seed=seed)[0] for env, (_, seed) in zip(envs, EPISODES)]
        runner.reset_batch([(env.prompt, env.prompt_assets, env.meta_info) for env in envs])
        bins: list[list[list[int]]] = [[] for _ in envs]
        for _ in range(STEPS):
            if all(o is None for o in observations):  # every episode ended: nothing left to decode
                break
            actions = runner.act_batch(observations)
            for i, (env, action) in enumerate(zip(envs, actions)):
                if action is None:
                    continue
                bins[i].append(runner.last_tokens[i].tolist())
                obs, _, terminated, truncated, _ = env.step(action)
                observations[i] = None if terminated or truncated else obs
        return bins
    finally:
        for env in envs:
            env.close()


def _runner():
    from midas.policy import load_policy

    torch.manual_seed(0)
    return load_policy(str(CHECKPOINT))


def test_released_checkpoint_decodes_the_recorded_bins() -> None:
    expected = json.loads(FIXTURE.read_text())
    runner = _runner()
    single = run_single(runner)
    assert [e["bins"] for e in single] == [e["bins"] for e in expected]
    for got, want in zip(single, expected):
        for a, b in zip(got["actions"], want["actions"]):
            for key in b:
                np.testing.assert_allclose(a[key], b[key], atol=1e-6, err_msg=f"{got['task']} {key}")
    assert run_batched(runner) == [e["bins"] for e in expected]


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        raise SystemExit("usage: python tests/test_decode_fixture.py --write  (rewrites the pinned bins)")
    FIXTURE.write_text(json.dumps(run_single(_runner()), indent=None, separators=(",", ":")) + "\n")
