"""Training: inverse-dynamics pretraining and multi-task fine-tuning (spec/midas.md, Algorithm 1).

`train(TrainConfig(...)) -> Path` runs the configured stages and returns the final checkpoint directory;
`midas train --config FILE` is the same from the command line (`midas.train.cli`). Both names load on first
use, so importing `midas.train.cli` to build the `midas` parser does not import torch."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from midas.train.config import TrainConfig
    from midas.train.loop import train

__all__ = ["TrainConfig", "train"]


def __getattr__(name: str) -> Any:
    if name == "TrainConfig":
        from midas.train.config import TrainConfig

        return TrainConfig
    if name == "train":
        from midas.train.loop import train

        return train
    raise AttributeError(f"module 'midas.train' has no attribute {name!r}")
