"""`midas data ...` sub-commands. `midas.cli` calls `add_data_commands`; each handler returns an exit code."""

from __future__ import annotations

import argparse
from typing import Callable

from midas.data.format import DatasetError


def _tasks(value: str) -> list[str]:
    return [t for t in value.split(",") if t]


def _generate(args: argparse.Namespace) -> int:
    from midas.data.generate import generate

    report = generate(args.out, partition=args.partition, tasks=args.tasks, episodes_per_task=args.episodes_per_task,
                      workers=args.workers, seed_offset=args.seed_offset, shard_size=args.shard_size)
    print(report)
    return 1 if report.shortfalls else 0


def _import_vima(args: argparse.Namespace) -> int:
    from midas.data.vima_import import import_vima

    report = import_vima(args.src, args.out, workers=args.workers, shard_size=args.shard_size)
    print(report)
    return 0


def _info(args: argparse.Namespace) -> int:
    from midas.data.inspect import dataset_info

    print(dataset_info(args.dir))
    return 0


def _validate(args: argparse.Namespace) -> int:
    from midas.data.validate import validate_dataset

    problems = validate_dataset(args.dir, checksums=not args.no_checksums)
    for p in problems:
        print(p)
    errors = [p for p in problems if p.severity == "error"]
    print(f"{args.dir}: {'INVALID' if errors else 'ok'} ({len(errors)} errors, {len(problems) - len(errors)} warnings)")
    return 1 if errors else 0


def _show(args: argparse.Namespace) -> int:
    from midas.data.inspect import show_trajectory

    print(show_trajectory(args.dir, args.index, args.out, args.seconds_per_frame))
    return 0


Handler = Callable[[argparse.Namespace], int]


def _guarded(func: Handler) -> Handler:
    """Dataset problems are user errors: print them, exit 2, no traceback."""

    def run(args: argparse.Namespace) -> int:
        try:
            return func(args)
        except (DatasetError, FileNotFoundError, IndexError, ValueError) as exc:
            print(f"error: {exc}")
            return 2

    return run


def add_data_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register `data` with its verbs generate, import-vima, info, validate, show."""
    data = subparsers.add_parser("data", help="generate, import and inspect trajectory datasets")
    verbs = data.add_subparsers(dest="data_command", required=True)

    g = verbs.add_parser("generate", help="oracle demonstrations from the simulator (resumable)")
    g.add_argument("--out", required=True)
    g.add_argument("--partition", default="train")
    g.add_argument("--tasks", type=_tasks, default=None, help="comma-separated; default: the partition's tasks")
    g.add_argument("--episodes-per-task", type=int, default=1000)
    g.add_argument("--workers", type=int, default=1)
    g.add_argument("--seed-offset", type=int, default=0)
    g.add_argument("--shard-size", type=int, default=256)
    g.set_defaults(func=_guarded(_generate))

    i = verbs.add_parser("import-vima", help="convert the released VIMA dataset (resumable)")
    i.add_argument("src")
    i.add_argument("--out", required=True)
    i.add_argument("--workers", type=int, default=1)
    i.add_argument("--shard-size", type=int, default=256)
    i.set_defaults(func=_guarded(_import_vima))

    n = verbs.add_parser("info", help="counts per task, steps histogram, size on disk")
    n.add_argument("dir")
    n.set_defaults(func=_guarded(_info))

    v = verbs.add_parser("validate", help="checksums, schema and readability; exit 1 if invalid")
    v.add_argument("dir")
    v.add_argument("--no-checksums", action="store_true", help="skip the sha256 pass")
    v.set_defaults(func=_guarded(_validate))

    s = verbs.add_parser("show", help="one trajectory as a GIF (front | top, prompt above)")
    s.add_argument("dir")
    s.add_argument("--index", type=int, default=0)
    s.add_argument("--out", required=True)
    s.add_argument("--seconds-per-frame", type=float, default=1.0)
    s.set_defaults(func=_guarded(_show))
