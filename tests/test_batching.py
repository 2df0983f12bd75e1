"""Batch composition: task grouping keeps batches single-task, covers each task's data, is a pure function of
(seed, epoch), and splits one global batch across ranks; "none" is DistributedSampler's order."""

from __future__ import annotations

from collections import Counter

import pytest
from torch.utils.data import DistributedSampler

from midas.train.batching import epoch_batches

KEYS = ["rotate"] * 37 + ["follow_order"] * 21 + ["visual_manipulation"] * 50


def test_task_batches_are_single_task_and_cover_each_task() -> None:
    batches = epoch_batches(KEYS, micro=8, world_size=1, rank=0, seed=3, epoch=0, grouping="task")
    assert all(len(b) == 8 and len({KEYS[i] for i in b}) == 1 for b in batches)
    flat = [i for b in batches for i in b]
    assert len(flat) == len(set(flat))
    per_task = Counter(KEYS[i] for i in flat)
    assert per_task == {"rotate": 32, "follow_order": 16, "visual_manipulation": 48}  # remainders dropped
    # Tasks are interleaved over the epoch, not run one after another.
    first_tasks = {KEYS[b[0]] for b in batches[:6]}
    assert len(first_tasks) > 1


def test_task_batches_depend_only_on_seed_and_epoch() -> None:
    a = epoch_batches(KEYS, 8, 1, 0, seed=3, epoch=1, grouping="task")
    assert a == epoch_batches(KEYS, 8, 1, 0, seed=3, epoch=1, grouping="task")
    assert a != epoch_batches(KEYS, 8, 1, 0, seed=3, epoch=2, grouping="task")
    assert a != epoch_batches(KEYS, 8, 1, 0, seed=4, epoch=1, grouping="task")


def test_ranks_split_one_global_batch_of_one_task() -> None:
    r0 = epoch_batches(KEYS, 4, 2, 0, seed=0, epoch=0, grouping="task")
    r1 = epoch_batches(KEYS, 4, 2, 1, seed=0, epoch=0, grouping="task")
    assert len(r0) == len(r1)
    for b0, b1 in zip(r0, r1):
        assert not set(b0) & set(b1)
        assert {KEYS[i] for i in b0 + b1} == {KEYS[b0[0]]}


def test_none_is_the_distributed_sampler_order() -> None:
    sampler = DistributedSampler(
        range(len(KEYS)),
        num_replicas=1,
        rank=0,
        shuffle=True,
        seed=5,  # type: ignore[arg-type]
        drop_last=True,
    )
    sampler.set_epoch(2)
    idx = list(sampler)
    expected = [idx[k : k + 8] for k in range(0, len(idx) - 7, 8)]
    assert epoch_batches(KEYS, 8, 1, 0, seed=5, epoch=2, grouping="none") == expected


def test_unknown_grouping_is_refused() -> None:
    with pytest.raises(ValueError, match="batch grouping"):
        epoch_batches(KEYS, 8, 1, 0, seed=0, epoch=0, grouping="length")


def test_stage_and_epoch_do_not_alias() -> None:
    """The trainer passes seed = config.seed + stage id: stage 0's epoch 1 must not replay stage 1's epoch 0."""
    assert epoch_batches(KEYS, 8, 1, 0, seed=0, epoch=1, grouping="task") != epoch_batches(
        KEYS, 8, 1, 0, seed=1, epoch=0, grouping="task"
    )
