"""The `midas` command: one verb per job (bench, data, train, eval, demo, ...).

Subcommands import their modules lazily so `midas bench list` stays instant and never loads torch."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _bench_list(args: argparse.Namespace) -> int:
    from midas.bench.partitions import LEVEL_TASKS, LONG_NAMES
    from midas.bench.tasks import TASK_NUMBERS, TASKS

    print("tasks:")
    for name, cls in TASKS.items():
        levels = [lvl for lvl, tasks in LEVEL_TASKS.items() if name in tasks and lvl != "train"]
        print(f"  T{TASK_NUMBERS[name]:<3d}{name:<28s}{cls.end_effector:<9s}max steps {cls.oracle_max_steps:<3d}levels {' '.join(levels)}")
    print("partitions:")
    long = {v: k for k, v in LONG_NAMES.items()}
    for lvl, tasks in LEVEL_TASKS.items():
        print(f"  {lvl:<6s}{long.get(lvl, ''):<30s}{len(tasks)} tasks")
    return 0


def _bench_run(args: argparse.Namespace) -> int:
    from midas.bench.partitions import resolve_suite
    from midas.bench.runner import EVAL_SEED_BASE, run_many
    from midas.bench.tasks import resolve_task

    task = resolve_task(args.task)
    partition, _ = resolve_suite(args.partition)  # a level, or a suite (icl, new) at its level's settings
    start = EVAL_SEED_BASE if args.seed is None else args.seed
    seeds = range(start, start + args.episodes)

    def show(r) -> None:
        print(f"seed {r.seed:>9d}  {'success' if r.success else 'FAIL   '}  steps {r.steps}  {1000 * r.seconds:7.1f} ms  {r.reason}")

    results = run_many(task, partition, seeds, args.policy, Path(args.video) if args.video else None, args.videos, show)
    rate = sum(r.success for r in results) / max(len(results), 1)
    ms = sorted(1000 * r.seconds for r in results)
    print(f"{task} @ {partition} ({args.policy}): success {100 * rate:.1f}% over {len(results)} episodes, "
          f"median {ms[len(ms) // 2]:.1f} ms/episode")  # fmt: skip
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"success_rate": rate, "episodes": [r.to_dict() for r in results]}, indent=1))
    if args.video:
        print(f"videos in {args.video}")
    return 0


def _bench_parser(sub: argparse._SubParsersAction) -> None:
    bench = sub.add_parser("bench", help="the benchmark: list tasks, run episodes")
    bsub = bench.add_subparsers(dest="bench_cmd", required=True)
    p = bsub.add_parser("list", help="tasks and partitions")
    p.set_defaults(func=_bench_list)
    p = bsub.add_parser("run", help="run episodes of one task with the oracle or a random policy")
    p.add_argument("--task", required=True, help="task name, alias or T-number (e.g. T1)")
    p.add_argument("--partition", default="L1", help="train, L1-L4 (or VIMA's long names), or a suite: icl, new")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--policy", choices=["oracle", "random"], default="oracle")
    p.add_argument("--seed", type=int, default=None, help="first seed (default: the evaluation seed base)")
    p.add_argument("--video", default=None, help="folder for rollout GIFs")
    p.add_argument("--videos", type=int, default=1, help="how many episodes to record")
    p.add_argument("--json", default=None, help="write per-episode results here")
    p.set_defaults(func=_bench_run)
    try:
        from midas.bench.gallery import add_gallery_command
    except ImportError:
        return
    add_gallery_command(bsub)


def _demo(args: argparse.Namespace) -> int:
    from midas.demo import run_demo

    return run_demo(Path(args.out))


def _add_commands(sub: argparse._SubParsersAction, module: str, hook: str) -> None:
    """Register a package's verbs. Each package owns its own argument parsing next to its code."""
    import importlib

    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as err:
        if err.name != module:
            raise
        return
    getattr(mod, hook)(sub)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="midas", description="MIDAS policies and the midas benchmark")
    sub = parser.add_subparsers(dest="cmd", required=True)
    _bench_parser(sub)
    for module, hook in (
        ("midas.data.cli", "add_data_commands"),
        ("midas.train.cli", "add_train_commands"),
        ("midas.evaluate.cli", "add_eval_commands"),
        ("midas.experiment", "add_experiment_commands"),
    ):
        _add_commands(sub, module, hook)
    demo = sub.add_parser("demo", help="the main job: data, training, evaluation and a report")
    demo.add_argument("--out", default="reports/demo")
    demo.set_defaults(func=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as err:
        print(f"midas: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
