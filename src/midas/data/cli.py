"""`midas data ...` sub-commands. `midas.cli` calls `add_data_commands`; each handler returns an exit code, and
bad input (a wrong task, an unusable folder) reaches `midas.cli.main`, which prints it in one line on stderr."""

from __future__ import annotations

import argparse

from midas.cli_common import (
    add_episodes,
    add_executor,
    add_quiet,
    add_seed,
    add_tasks,
    add_verb,
    add_workers,
    quiet_progress_bars,
)


def _generate(args: argparse.Namespace) -> int:
    from midas.data.generate import generate
    from midas.data.seeds import TRAIN_SEED_BASE

    if args.quiet:
        quiet_progress_bars()
    report = generate(
        args.out,
        partition=args.partition,
        tasks=args.tasks,
        episodes_per_task=args.episodes_per_task,
        workers=args.workers,
        seed_offset=args.seed - TRAIN_SEED_BASE,
        shard_size=args.shard_size,
        executor=args.executor,
        ray_address=args.ray_address,
    )
    print(report)
    return 1 if report.shortfalls else 0


def _import_vima(args: argparse.Namespace) -> int:
    from midas.data.vima_import import import_vima
    from midas.errors import MidasError

    if args.quiet:
        quiet_progress_bars()
    report = import_vima(args.src, args.out, workers=args.workers, shard_size=args.shard_size)
    print(report)
    if report.skipped:  # the per-trajectory reasons are in the report above; the exit code says "fell short"
        raise MidasError(
            f"{len(report.skipped)} trajectories or folders skipped (reasons listed above); fix or "
            f"remove them and rerun: the {report.imported + report.already_present} imported are kept"
        )
    return 0


def _info(args: argparse.Namespace) -> int:
    from midas.data.inspect import dataset_info

    print(dataset_info(args.dir))
    return 0


def _validate(args: argparse.Namespace) -> int:
    from midas.data.validate import validate_dataset

    problems = validate_dataset(args.dir, checksums=not args.no_checksums, deep=args.deep)
    for p in problems:
        print(p)
    errors = [p for p in problems if p.severity == "error"]
    print(f"{args.dir}: {'INVALID' if errors else 'ok'} ({len(errors)} errors, {len(problems) - len(errors)} warnings)")
    return 1 if errors else 0


def _show(args: argparse.Namespace) -> int:
    from midas.data.inspect import show_trajectory

    try:
        print(show_trajectory(args.dir, args.index, args.out, args.seconds_per_frame))
    except IndexError as exc:  # an index past the dataset's end is bad input, not a bug
        raise ValueError(str(exc)) from exc
    return 0


def add_data_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register `data` with its verbs generate, import-vima, info, validate, show."""
    data = add_verb(subparsers, "data", "generate, import and inspect trajectory datasets")
    verbs = data.add_subparsers(dest="data_command", required=True)

    g = add_verb(verbs, "generate", "oracle demonstrations from the simulator (resumable)")
    g.add_argument("--out", required=True, help="dataset folder (created; rerun the same command to resume)")
    g.add_argument("--partition", default="train", help="train, L1-L4 or VIMA's long level names")
    add_tasks(
        g,
        "comma list of names, aliases or T-numbers, or 'all' = the partition's tasks (train, L1, L2: the "
        "13 training tasks; L3: 12; L4: its 4) (default: all)",
    )
    add_episodes(g, 1000, "successful episodes per task")
    add_workers(g, 1, "worker processes (with --executor ray and no --ray-address: the local Ray instance's CPUs)")
    add_executor(g)
    add_seed(g, 0, "first training seed; seeds stay below the evaluation range (10,000,000)", old="--seed-offset")
    g.add_argument("--shard-size", type=int, default=256, help="trajectories per HDF5 shard")
    add_quiet(g)
    g.set_defaults(func=_generate)

    i = add_verb(verbs, "import-vima", "convert the released VIMA dataset (resumable)")
    i.add_argument("src", help="the unpacked VIMA data folder (holds visual_manipulation/, rotate/, ...)")
    i.add_argument("--out", required=True, help="dataset folder")
    add_workers(i, 1)
    i.add_argument("--shard-size", type=int, default=256, help="trajectories per HDF5 shard")
    add_quiet(i)
    i.set_defaults(func=_import_vima)

    n = add_verb(verbs, "info", "counts per task, steps histogram, size on disk")
    n.add_argument("dir", help="dataset folder")
    n.set_defaults(func=_info)

    v = add_verb(verbs, "validate", "checksums, schema and readability; exit 1 if invalid")
    v.add_argument("dir", help="dataset folder")
    depth = v.add_mutually_exclusive_group()
    depth.add_argument("--no-checksums", action="store_true", help="skip the sha256 pass (sizes and schema only)")
    depth.add_argument(
        "--deep",
        action="store_true",
        help="also decode every dataset, verifying its fletcher32 chunk checksums (reads the whole dataset)",
    )
    v.set_defaults(func=_validate)

    s = add_verb(verbs, "show", "one trajectory as a GIF (front | top, prompt above)")
    s.add_argument("dir", help="dataset folder")
    s.add_argument("--index", type=int, default=0, help="which trajectory, in manifest order")
    s.add_argument("--out", required=True, help="the GIF file to write")
    s.add_argument("--seconds-per-frame", type=float, default=1.0, help="GIF frame duration")
    s.set_defaults(func=_show)
