"""The data a training stage reads: the dataset checked and its task list resolved before the first step, each
trajectory seen through the stage's transform with randomness keyed by (seed, stage, epoch, index), and the
picklable collate function DataLoader workers call."""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence

import numpy as np
from torch.utils.data import Dataset

from midas.data.format import DatasetError
from midas.data.manifest import read_manifest
from midas.data.sample import Sample
from midas.data.validate import validate_dataset
from midas.errors import ConfigError
from midas.policy.actions import ActionTokenizer
from midas.policy.collate import Batch, collate
from midas.policy.prompt_tokenizer import PromptTokenizer
from midas.train.config import TrainConfig
from midas.train.objectives import SampleTransform


class StageDataset(Dataset):
    """A trajectory dataset seen through one stage's transform; randomness keyed by (seed, stage, epoch, index)."""

    def __init__(self, base: Dataset, transform: SampleTransform, seed: int, stage_id: int, train: bool) -> None:
        self.base, self.transform, self.seed, self.stage_id, self.train = base, transform, seed, stage_id, train
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.base)  # type: ignore[arg-type]

    @functools.cached_property
    def tasks(self) -> list[str]:
        """The task of every index: what task-grouped batching groups by, read once rather than every epoch."""
        return [self.base.record(i).task for i in range(len(self))]  # type: ignore[attr-defined]

    def __getitem__(self, index: int) -> Sample:
        rng = np.random.default_rng([self.seed, self.stage_id, self.epoch, index])
        return self.transform(self.base[index], rng, self.train)


class Collator:
    """Picklable collate_fn for DataLoader workers."""

    def __init__(self, config: TrainConfig) -> None:
        self.actions = ActionTokenizer(action_dims=config.policy.action_dims)
        self.prompts = PromptTokenizer.from_config(config.policy)
        self.max_prompt_tokens = config.policy.max_prompt_tokens

    def __call__(self, samples: Sequence[Sample]) -> Batch:
        return collate(samples, self.actions, self.prompts, self.max_prompt_tokens)


def _canonical_task(name: str) -> str:
    """The benchmark's name for a task alias or T-number; a name it does not know (an imported dataset's
    own task) stays as it is."""
    from midas.bench.tasks import resolve_task

    try:
        return resolve_task(name)
    except ValueError:
        return name


def check_dataset(config: TrainConfig) -> list[str]:
    """Validate the dataset before the first step and resolve the task list (tasks minus exclude_tasks). With
    `data.validate_checksums` (the default) every shard's sha256 is compared with the manifest, so damage that
    no cheaper check sees stops the run before it trains on it."""
    root = config.data.path
    if not os.path.isdir(root):
        raise DatasetError(f"dataset folder {root} does not exist (generate one with `midas data generate`)")
    errors = [str(p) for p in validate_dataset(root, checksums=config.data.validate_checksums) if p.severity == "error"]
    if errors:
        raise DatasetError(f"dataset {root} is not usable:\n  " + "\n  ".join(errors[:20]))
    counts = read_manifest(root).counts
    # Names are compared canonically (T9 = twist), so an alias in the config, or in a dataset written before
    # generation canonicalised its names, cannot let an excluded task leak into training.
    stored: dict[str, list[str]] = {}
    for t in sorted(counts):
        stored.setdefault(_canonical_task(t), []).append(t)
    wanted = [_canonical_task(t) for t in config.data.tasks] if config.data.tasks is not None else list(stored)
    unknown = sorted(set(wanted) - set(stored))
    if unknown:
        raise ConfigError(f"data.tasks {unknown} not in dataset {root} (has {sorted(counts)})")
    excluded = {_canonical_task(t) for t in config.data.exclude_tasks}
    tasks = [name for t in dict.fromkeys(wanted) if t not in excluded for name in stored[t]]
    if not tasks:
        raise ConfigError(f"no tasks left after data.exclude_tasks={config.data.exclude_tasks}")
    return tasks
