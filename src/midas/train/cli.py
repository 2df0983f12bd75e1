"""`midas train | pretrain | finetune`: thin argparse front-ends over `midas.train.train`.

`pretrain` and `finetune` are `train` with the other stage switched off, so all three share one config format
and resume the same way."""

from __future__ import annotations

import argparse
import sys

from midas.data.format import DatasetError
from midas.train.checkpoint import CheckpointError
from midas.train.config import TrainConfig
from midas.train.loop import train


def _config(args: argparse.Namespace, extra: list[str]) -> TrainConfig:
    return TrainConfig.load(args.config, [*extra, *args.override])


def _run(config: TrainConfig, resume: bool) -> int:
    try:
        final = train(config, resume=resume)
    except (DatasetError, CheckpointError) as exc:
        print(f"midas train: error: {exc}", file=sys.stderr)
        return 2
    print(f"final checkpoint: {final}")
    return 0


def _train(args: argparse.Namespace) -> int:
    return _run(_config(args, []), args.resume)


def _pretrain(args: argparse.Namespace) -> int:
    return _run(_config(args, ["finetune.enabled=false", "pretrain.enabled=true"]), args.resume)


def _finetune(args: argparse.Namespace) -> int:
    extra = ["pretrain.enabled=false", "finetune.enabled=true"]
    if args.init:
        extra.append(f"finetune.init={args.init}")
    config = _config(args, extra)
    if config.finetune.init is None:
        print("midas finetune: error: --init CKPT (or finetune.init in the config) is required; "
              "use `midas train` to pretrain first", file=sys.stderr)
        return 2
    return _run(config, args.resume)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, help="YAML or JSON TrainConfig")
    p.add_argument("--override", action="append", default=[], metavar="KEY=VALUE",
                   help="e.g. optim.lr=3e-4, policy.variant=vima, data.exclude_tasks=[twist,follow_order]")
    p.add_argument("--resume", action="store_true", help="continue the run in `out` from its latest checkpoint")


def add_train_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register train / pretrain / finetune on the top-level `midas` parser."""
    p = subparsers.add_parser("train", help="pretrain then fine-tune a policy (either stage can be disabled)")
    _common(p)
    p.set_defaults(func=_train)
    p = subparsers.add_parser("pretrain", help="the pretraining stage only")
    _common(p)
    p.set_defaults(func=_pretrain)
    p = subparsers.add_parser("finetune", help="multi-task fine-tuning from a checkpoint")
    _common(p)
    p.add_argument("--init", default=None, help="checkpoint directory to start from")
    p.set_defaults(func=_finetune)
