"""Shared fixtures for the training tests: a tiny on-disk dataset and a tiny TrainConfig. Holds no tests."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from test_data_helpers import synthetic_episode

from midas.data.manifest import Manifest, write_manifest
from midas.data.writer import ShardWriter
from midas.policy.synthetic import tiny_config
from midas.train.config import (
    DataConfig,
    FinetuneConfig,
    LogConfig,
    OptimConfig,
    PretrainConfig,
    TrainConfig,
    TurnStageConfig,
)


def write_tiny_dataset(
    root: str | os.PathLike, n: int = 16, shard_size: int = 8, tasks: tuple[str, str] = ("rearrange", "rotate")
) -> str:
    """n episodes alternating between two task names (even seeds the first)."""
    root = os.fspath(root)
    os.makedirs(root, exist_ok=True)
    episodes = [synthetic_episode(s, task=tasks[s % 2], n_steps=2) for s in range(n)]
    m = Manifest(origin={"kind": "test"})
    for k in range(0, n, shard_size):
        w = ShardWriter(os.path.join(root, f"shard-000-{k // shard_size:05d}.h5"), shard_size)
        for ep in episodes[k : k + shard_size]:
            w.add(ep)
        m.shards.append(w.close())
    write_manifest(root, m)
    return root


def kill_after_step_code(step: int) -> str:
    """Python source that makes the process SIGKILL itself once a stage has taken optimizer step `step` and
    logged, validated and checkpointed after it: the crash the resume tests inject, installed by them (a wrapper
    around Trainer._after_step in their subprocess) rather than shipped in midas as a hook."""
    return (
        "import os, signal\n"
        "from midas.train.loop import Trainer\n"
        "_after_step = Trainer._after_step\n"
        "def _after_step_then_kill(self, run, *args):\n"
        "    _after_step(self, run, *args)\n"
        f"    if run.progress.step == {step}:\n"
        "        os.kill(os.getpid(), signal.SIGKILL)\n"
        "Trainer._after_step = _after_step_then_kill\n"
    )


def tiny_train_config(
    data_path: str, out: str | Path, pretrain_steps: int = 4, finetune_steps: int = 4, **sections
) -> TrainConfig:
    """fp32, no workers, every step logged: the settings under which resume must be bit-exact. `sections` change
    fields of one section each (`optim=dict(lr=1e-3)`), applied before the config is built and validated."""
    parts = dict(
        data=DataConfig(path=data_path, val_fraction=0.2, workers=0),
        policy=tiny_config(prompt_encoder="none", dropout=0.1),
        optim=OptimConfig(lr=3e-3, min_lr=1e-5, warmup_fraction=0.1, batch_size=4),
        pretrain=PretrainConfig(steps=pretrain_steps, two_step_steps=2),
        finetune=FinetuneConfig(steps=finetune_steps),
        turn=TurnStageConfig(),
        log=LogConfig(
            log_every=1, eval_every=2, val_batches=1, checkpoint_every=2, keep_last=2, tensorboard=False, progress=False
        ),
    )
    for name, changes in sections.items():
        parts[name] = dataclasses.replace(parts[name], **changes)
    return TrainConfig(out=str(out), seed=0, precision="fp32", device="cpu", threads=1, **parts)
