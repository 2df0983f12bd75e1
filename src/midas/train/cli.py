"""`midas train | pretrain | finetune`: thin argparse front-ends over `midas.train.train`.

`pretrain` and `finetune` are `train` with the other stage switched off, so all three share one config format
and resume the same way. Torch is imported by the handlers only: building the `midas` parser stays instant."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from midas.cli_common import add_quiet, add_seed, add_verb, fail

if TYPE_CHECKING:
    from midas.train.config import TrainConfig

CONFIG_HELP = (
    "Config fields: `midas train --print-config` prints every field with its default (as YAML, a valid "
    "--config file); --override KEY=VALUE sets one, e.g. optim.lr=3e-4. Exit codes (midas.errors): 2 a bad "
    "config or flag; 3 no usable checkpoint to resume (a damaged newest one is skipped by itself); 5 the "
    "out folder locked by another run, a full disk or GPU memory exhausted; 128+N stopped by signal N, "
    "continue with --resume."
)


def _config(args: argparse.Namespace, extra: list[str]) -> TrainConfig:
    from midas.train.config import TrainConfig, apply_overrides

    shortcuts = [f"{key}={value}" for key, value in (("out", args.out), ("seed", args.seed)) if value is not None]
    shortcuts += ["log.progress=false"] if args.quiet else []
    overrides = [*extra, *shortcuts, *args.override]
    if args.config:
        return TrainConfig.load(args.config, overrides)
    return TrainConfig.from_dict(apply_overrides(TrainConfig().to_dict(), overrides))  # --print-config alone


def _run(args: argparse.Namespace, extra: list[str], needs_init: bool = False) -> int:
    """`needs_init`: `midas finetune`, which continues a pretrained policy, refuses to start without one, so a
    forgotten --init cannot quietly train from scratch. `midas train` with pretraining disabled is the explicit way
    to do that (the w/o Pretrain rows)."""
    import json

    import yaml

    from midas.train.loop import train

    config = _config(args, extra)
    if args.print_config:
        sys.stdout.write(yaml.safe_dump(json.loads(json.dumps(config.to_dict())), sort_keys=False))
        return 0
    if not args.config:
        return fail(args, "--config FILE is required (`--print-config` shows the fields and their defaults)")
    if needs_init and config.finetune.init is None:
        return fail(
            args,
            "--init CKPT (or finetune.init in the config) is required; `midas train` pretrains first, and "
            "`midas train --override pretrain.enabled=false` fine-tunes from scratch",
        )
    from midas.train.memory import exec_with_allocator

    exec_with_allocator(config.allocator)  # may restart this command on jemalloc, before any work
    print(f"final checkpoint: {train(config, resume=args.resume)}")
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default=None, help="YAML or JSON TrainConfig (required unless --print-config)")
    p.add_argument(
        "--override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="e.g. optim.lr=3e-4, policy.variant=vima, data.exclude_tasks=[twist,follow_order]; repeatable",
    )
    p.add_argument("--out", default=None, help="run folder (the config's `out`)")
    add_seed(p, None, "training seed (the config's `seed`)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in `out` from its latest checkpoint (also one saved on SIGTERM/Ctrl-C)",
    )
    p.add_argument("--print-config", action="store_true", help="print the resolved config as YAML and exit")
    add_quiet(p)


def add_train_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register train / pretrain / finetune on the top-level `midas` parser."""
    p = add_verb(
        subparsers, "train", "pretrain then fine-tune a policy (either stage can be disabled)", epilog=CONFIG_HELP
    )
    _common(p)
    p.set_defaults(func=lambda a: _run(a, []))
    p = add_verb(subparsers, "pretrain", "the pretraining stage only", epilog=CONFIG_HELP)
    _common(p)
    p.set_defaults(func=lambda a: _run(a, ["finetune.enabled=false", "pretrain.enabled=true"]))
    p = add_verb(subparsers, "finetune", "multi-task fine-tuning from a checkpoint", epilog=CONFIG_HELP)
    _common(p)
    p.add_argument("--init", default=None, help="checkpoint directory to start from (the config's finetune.init)")
    p.set_defaults(
        func=lambda a: _run(
            a,
            ["pretrain.enabled=false", "finetune.enabled=true", *([f"finetune.init={a.init}"] if a.init else [])],
            needs_init=True,
        )
    )
