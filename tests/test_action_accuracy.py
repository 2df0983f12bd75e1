"""benchmarks/action_accuracy.py: --tasks keeps only the named tasks, and --by-step splits a task's counts by step
index without losing or double-counting a step (the per-step tables add up to the per-task one)."""

from __future__ import annotations

import numpy as np
import torch
from test_train_helpers import write_tiny_dataset

import benchmarks.action_accuracy as acc
from midas.policy import Policy
from midas.policy.synthetic import tiny_config


def test_per_step_counts_add_up_to_the_per_task_counts_and_tasks_filter(tmp_path) -> None:
    root = write_tiny_dataset(tmp_path / "data", n=8, shard_size=8)  # rearrange and rotate, 2 steps each
    torch.manual_seed(0)
    policy = Policy(tiny_config())
    whole = acc.accuracy(policy, root, "train", 8, 0.0)
    steps = acc.accuracy(policy, root, "train", 8, 0.0, by_step=True)
    assert set(whole) == {"rearrange", "rotate"}
    assert set(steps) == {f"{t} step {k}" for t in whole for k in (1, 2)}
    for task, counts in whole.items():
        assert counts[0, 0] == 4 * 2  # four trajectories of two steps
        np.testing.assert_array_equal(counts, steps[f"{task} step 1"] + steps[f"{task} step 2"])
    only = acc.accuracy(policy, root, "train", 8, 0.0, tasks=["rotate"])
    assert set(only) == {"rotate"}
    np.testing.assert_array_equal(only["rotate"], whole["rotate"])


def test_the_inverse_dynamics_objective_scores_the_rewritten_prompt(tmp_path, monkeypatch) -> None:
    """--objective inverse_dynamics hands the policy each trajectory as pretraining rewrote it (its observations as
    the prompt's frames), the same steps counted."""
    root = write_tiny_dataset(tmp_path / "data", n=4, shard_size=4)
    torch.manual_seed(0)
    policy = Policy(tiny_config())
    seen = []
    real = acc.collate
    monkeypatch.setattr(acc, "collate", lambda samples, *a: seen.extend(s.prompt for s in samples) or real(samples, *a))
    plain = acc.accuracy(policy, root, "train", 4, 0.0)
    assert not any(p.startswith("Follow this motion:") for p in seen)
    seen.clear()
    rewritten = acc.accuracy(policy, root, "train", 4, 0.0, objective="inverse_dynamics")
    assert len(seen) == 4 and all(p == "Follow this motion: {frame_0} {frame_1} {frame_2}." for p in seen)
    assert {t: c[0, 0] for t, c in rewritten.items()} == {t: c[0, 0] for t, c in plain.items()}
