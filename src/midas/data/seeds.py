"""Seed ranges: training data and evaluation never share an episode.

VIMA's generator starts at seed 0 and bumps the seed past failed episodes; evaluation should use seeds no
training episode could have used (spec/vima-bench.md §7, §8). Keeping both bases here makes the split a single,
checkable fact instead of a convention scattered over scripts."""

from __future__ import annotations

from midas.contract import EVAL_SEED_BASE, TRAIN_SEED_BASE

# Generation is cut into units of CHUNK_EPISODES successes per task; unit c owns the seed range
# [base + c*W, base + (c+1)*W) with W = CHUNK_EPISODES * SEED_INFLATION. The ranges are disjoint, so the set of
# seeds does not depend on how many workers run or where a run was interrupted (VIMA used 500 x 2).
CHUNK_EPISODES = 100
SEED_INFLATION = 4


def check_train_seed(seed: int) -> int:
    """Return `seed` if it lies in the training range, else raise: a training seed >= EVAL_SEED_BASE would leak
    an evaluation episode into the training data."""
    if not TRAIN_SEED_BASE <= seed < EVAL_SEED_BASE:
        raise ValueError(f"training seed {seed} outside [{TRAIN_SEED_BASE}, {EVAL_SEED_BASE})")
    return seed
