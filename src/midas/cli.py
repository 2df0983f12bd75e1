"""The `midas` command: one verb per job (bench, data, train, eval, demo, ...).

Subcommands import their modules lazily so `midas --help` and `midas bench list` stay instant and never load
torch (tests/test_cli.py checks the imports). The shared flags and the error style are in `midas.cli_common`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from midas.cli_common import (
    Formatter,
    add_episodes,
    add_quiet,
    add_seed,
    add_tasks,
    add_verb,
    add_videos,
    deprecated,
    fail,
)
from midas.errors import describe, exit_code


def _bench_list(args: argparse.Namespace) -> int:
    from midas.bench.partitions import LEVEL_TASKS, LONG_NAMES
    from midas.bench.tasks import TASK_NUMBERS, TASKS

    print("tasks:")
    for name, cls in TASKS.items():
        levels = [lvl for lvl, tasks in LEVEL_TASKS.items() if name in tasks and lvl != "train"]
        print(
            f"  T{TASK_NUMBERS[name]:<3d}{name:<28s}{cls.end_effector:<9s}max steps {cls.oracle_max_steps:<3d}levels {' '.join(levels)}"
        )
    print("partitions:")
    long = {v: k for k, v in LONG_NAMES.items()}
    for lvl, tasks in LEVEL_TASKS.items():
        print(f"  {lvl:<6s}{long.get(lvl, ''):<30s}{len(tasks)} tasks")
    return 0


def _bench_run(args: argparse.Namespace) -> int:
    from midas.bench.partitions import resolve_suite
    from midas.bench.runner import run_many
    from midas.bench.tasks import resolve_task
    from midas.contract import EVAL_SEED_BASE

    if not args.tasks:
        return fail(args, "--tasks is required, e.g. --tasks T1,T3 (`midas bench list` shows them)")
    if args.episodes_per_task < 1:
        return fail(args, f"--episodes-per-task must be >= 1, got {args.episodes_per_task}")
    if args.videos < 0:
        return fail(args, f"--videos must be >= 0, got {args.videos}")
    tasks = list(dict.fromkeys(resolve_task(t) for t in args.tasks))  # every name checked before the first episode
    partition, _ = resolve_suite(args.partition)  # a level, or a suite (icl, new) at its level's settings
    start = EVAL_SEED_BASE if args.seed is None else args.seed
    seeds = range(start, start + args.episodes_per_task)
    out = Path(args.out) if args.out else None

    def show(r) -> None:
        if not args.quiet:
            print(
                f"seed {r.seed:>9d}  {'success' if r.success else 'FAIL   '}  steps {r.steps}  {1000 * r.seconds:7.1f} ms  {r.reason}"
            )

    summary = {}
    for task in tasks:
        videos = out / "videos" / task if out and args.videos > 0 else None
        results = run_many(task, partition, seeds, args.policy, videos, args.videos, show)
        rate = sum(r.success for r in results) / max(len(results), 1)
        ms = sorted(1000 * r.seconds for r in results)
        print(f"{task} @ {partition} ({args.policy}): success {100 * rate:.1f}% over {len(results)} episodes, "
              f"median {ms[len(ms) // 2]:.1f} ms/episode")  # fmt: skip
        summary[task] = {"success_rate": rate, "episodes": [r.to_dict() for r in results]}
    for path in [out / "results.json"] if out else []:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"partition": partition, "policy": args.policy, "tasks": summary}, indent=1))
        print(f"results in {path}" + (f", videos in {out / 'videos'}" if args.videos > 0 else ""))
    if args.json:  # the deprecated single-task file, kept in its old layout
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(next(iter(summary.values())), indent=1))
    return 0


def _gallery(args: argparse.Namespace) -> int:
    from midas.bench.gallery import build_gallery
    from midas.bench.tasks import resolve_task

    tasks = None if args.tasks in (None, ["all"]) else [resolve_task(t) for t in args.tasks]
    print(build_gallery(Path(args.out), seed=args.seed, tasks=tasks))
    return 0


def _bench_parser(sub: argparse._SubParsersAction) -> None:
    bench = add_verb(sub, "bench", "the benchmark: list tasks, run episodes, an HTML gallery")
    bsub = bench.add_subparsers(dest="bench_cmd", required=True)
    p = add_verb(bsub, "list", "tasks and partitions")
    p.set_defaults(func=_bench_list)
    p = add_verb(bsub, "run", "run episodes with the oracle or a random policy")
    add_tasks(p, "comma list of task names, aliases or T-numbers, e.g. T1,T3 (required)", deprecated_flag="--task")
    p.add_argument("--partition", default="L1", help="train, L1-L4 (or VIMA's long names), or a suite: icl, new")
    add_episodes(p, 10, "episodes per task")
    p.add_argument("--policy", choices=["oracle", "random"], default="oracle", help="who acts")
    add_seed(p, None, "first seed (default: the evaluation seed base, 10,000,000)")
    p.add_argument("--out", default=None, help="folder for results.json and videos/<task>/*.gif (default: print only)")
    add_videos(p, 1, "GIFs of the first N episodes of each task (with --out)")
    add_quiet(p)
    deprecated(p, "--video", "--out", "out")
    p.add_argument("--json", default=None, help=argparse.SUPPRESS)  # deprecated: --out DIR writes DIR/results.json
    p.set_defaults(func=_bench_run)
    g = add_verb(bsub, "gallery", "an HTML page with one oracle episode of every task and level")
    g.add_argument("--out", required=True, help="folder for index.html (created if missing)")
    add_seed(g, None, "one seed for all episodes (default: the first evaluation seed)")
    add_tasks(g, "only these tasks, a comma list (default: all)")
    g.set_defaults(func=_gallery)


def _demo(args: argparse.Namespace) -> int:
    from midas.experiments.demo import run_demo

    return run_demo(Path(args.out))


def _view(args: argparse.Namespace) -> int:
    import time

    from midas.evaluate.view import build_view, serve

    if args.prompts < 0:
        return fail(args, f"--prompts must be >= 0, got {args.prompts}")
    t0 = time.time()
    page = build_view(args.runs, args.out, prompts_per_task=args.prompts, test=args.test)
    print(f"wrote {page} in {time.time() - t0:.1f} s; open it in a browser (no server needed)")
    if args.serve:
        serve(page.parent, args.port)
    return 0


def _add_commands(sub: argparse._SubParsersAction, module: str, hook: str) -> None:
    """Register a package's verbs. Each package owns its own argument parsing next to its code.

    An import error propagates: every verb module is part of the core install (the optional extras, torch and
    wandb, are imported by the handlers that need them, never at registration), so a module that fails to import
    is a broken package, not a missing verb."""
    import importlib

    getattr(importlib.import_module(module), hook)(sub)


def build_parser() -> argparse.ArgumentParser:
    from midas import __version__

    parser = argparse.ArgumentParser(
        prog="midas", description="MIDAS policies and the midas benchmark", formatter_class=Formatter
    )
    parser.add_argument("--version", action="version", version=f"midas {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="show the traceback of any error (exit codes: midas.errors)"
    )
    sub = parser.add_subparsers(dest="cmd", required=True, metavar="VERB")
    _bench_parser(sub)
    for module, hook in (
        ("midas.data.cli", "add_data_commands"),
        ("midas.train.cli", "add_train_commands"),
        ("midas.evaluate.cli", "add_eval_commands"),
        ("midas.experiments.cli", "add_experiment_commands"),
    ):
        _add_commands(sub, module, hook)
    from midas.evaluate.view import DEFAULT_PROMPTS  # light: no torch, no pybullet

    view = add_verb(sub, "view", "a static HTML explorer of evaluation results: table, episodes, filters, GIFs")
    view.add_argument(
        "runs", nargs="+", help="results folders of `midas eval` (the first is the baseline of differences)"
    )
    view.add_argument("--out", required=True, help="folder for index.html, prompts/ and gifs/ (created if missing)")
    view.add_argument(
        "--prompts",
        type=int,
        default=DEFAULT_PROMPTS,
        help="episodes per task-level whose prompt images are rebuilt (~0.1 s each)",
    )
    view.add_argument(
        "--test", choices=["ztest", "overlap"], default="ztest", help="how to call a difference beyond noise"
    )
    view.add_argument("--serve", action="store_true", help="then serve the folder on http://127.0.0.1:PORT")
    view.add_argument("--port", type=int, default=8000, help="port for --serve (0 = any free one)")
    view.set_defaults(func=_view)
    demo = add_verb(sub, "demo", "the main job: data, training, evaluation and a report")
    demo.add_argument("--out", default="reports/demo", help="folder for the data, runs and index.html")
    demo.set_defaults(func=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except Exception as err:
        code = exit_code(err)
        if code is None or args.debug:
            raise
        print(f"{getattr(args, 'prog', 'midas')}: error: {describe(err)}", file=sys.stderr)
        return code
    except KeyboardInterrupt:
        print(f"{getattr(args, 'prog', 'midas')}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
