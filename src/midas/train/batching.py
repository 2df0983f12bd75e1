"""Which trajectories go into which micro-batch, per rank and epoch.

Why group by task: a batch is padded to its longest prompt and its longest trajectory, and VIMA-Bench tasks
differ a lot in both (a rotate prompt is ~9 tokens and one step; follow_order's is ~26 tokens with a video of
scenes, and 2-4 steps). In a shuffled multi-task batch nearly every batch holds one long sample, so every step
pays the long-task price: on the demo's three tasks a mixed batch of 16 costs ~630 ms against 113-278 ms for a
single-task one (2M, bf16, 2-core CPU). Task-homogeneous batches keep each task's share of the data (and of
the gradient steps) and only remove the padding.

Both groupings are a pure function of (seed, epoch), like DistributedSampler, so a resumed run sees the same
batches, and every rank takes its own micro-batch of the same global batch (ranks stay in lockstep on task)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from torch.utils.data import DistributedSampler

from midas.train.config import BATCH_GROUPINGS


def epoch_batches(
    keys: Sequence[str], micro: int, world_size: int, rank: int, seed: int, epoch: int, grouping: str
) -> list[list[int]]:
    """Micro-batches of dataset indices for `rank` in `epoch`. `keys[i]` is the group of index i (its task).

    "none": DistributedSampler's shuffled order cut into consecutive micro-batches (every batch mixes tasks).
    "task": each task's indices shuffled and cut into global batches (world_size * micro), the remainder of each
    task dropped, the global batches shuffled together; each rank reads its slice of every global batch."""
    if grouping == "none":
        sampler = DistributedSampler(
            range(len(keys)),
            num_replicas=world_size,
            rank=rank,
            shuffle=True,  # type: ignore[arg-type]
            seed=seed,
            drop_last=True,
        )
        sampler.set_epoch(epoch)
        idx = list(sampler)
        return [idx[k : k + micro] for k in range(0, len(idx) - micro + 1, micro)]
    if grouping != "task":
        raise ValueError(f"batch grouping must be one of {BATCH_GROUPINGS}, got {grouping!r}")
    # Seeded by the pair, not seed + epoch: the trainer passes seed = config.seed + stage id, and a sum would give
    # stage s at epoch e+1 the same order as stage s+1 at epoch e.
    rng = np.random.default_rng([seed, epoch])
    by_key: dict[str, list[int]] = {}
    for i, k in enumerate(keys):
        by_key.setdefault(k, []).append(i)
    size = micro * world_size
    global_batches = []
    for k in sorted(by_key):
        members = by_key[k]
        order = [members[j] for j in rng.permutation(len(members)).tolist()]
        global_batches += [order[s : s + size] for s in range(0, len(order) - size + 1, size)]
    shuffled = [global_batches[j] for j in rng.permutation(len(global_batches)).tolist()]
    return [b[rank * micro : (rank + 1) * micro] for b in shuffled]
