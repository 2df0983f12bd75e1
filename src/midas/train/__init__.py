"""Training: inverse-dynamics pretraining and multi-task fine-tuning (spec/midas.md, Algorithm 1).

`train(TrainConfig(...)) -> Path` runs the configured stages and returns the final checkpoint directory;
`midas train --config FILE` is the same from the command line (`midas.train.cli`)."""

from midas.train.config import TrainConfig
from midas.train.loop import train

__all__ = ["TrainConfig", "train"]
