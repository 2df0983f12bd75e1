"""`midas eval` and `midas compare`; the lead wires `add_eval_commands` into `midas/cli.py`.

Handlers import the evaluator lazily so `midas --help` stays instant, and return an exit code."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from midas.cli_common import (
    add_episodes,
    add_executor,
    add_quiet,
    add_seed,
    add_tasks,
    add_verb,
    add_videos,
    add_workers,
    fail,
)


def _eval(args: argparse.Namespace) -> int:
    from midas.contract import EVAL_SEED_BASE
    from midas.evaluate.results import lost_text
    from midas.evaluate.runner import evaluate

    spec = args.checkpoint if args.checkpoint else args.policy
    try:
        results = evaluate(
            spec,
            partition=args.partition,
            tasks=",".join(args.tasks),  # the string the episode log of an earlier run recorded
            episodes_per_task=args.episodes_per_task,
            workers=args.workers,
            out=args.out,
            seed_base=EVAL_SEED_BASE if args.seed is None else args.seed,
            videos_per_task=args.videos,
            pure_text=args.pure_text,
            envs_per_worker=args.envs_per_worker,
            backend=args.backend,
            progress=not args.quiet,
            executor=args.executor,
            ray_address=args.ray_address,
            allow_training_seeds=args.allow_training_seeds,
        )
    except RuntimeError as err:  # a policy that cannot be built (a missing backend is a ConfigError: one line)
        return fail(args, err)
    for g in results["groups"]:
        mean = "n/a" if g["mean_success_pct"] is None else f"{g['mean_success_pct']:.1f}%"
        same = g["paper_mean_same_tasks_pct"]  # never the paper's whole-level mean beside a mean over fewer tasks
        paper = "" if same is None else f"   (paper reference over the same {g['tasks_evaluated']} tasks: {same:.1f}%)"
        missing = f"   not implemented: {' '.join(g['tasks_not_implemented'])}" if g["tasks_not_implemented"] else ""
        lost = f"   lost: {g['lost']} episodes (not in the rate)" if g.get("lost") else ""
        print(
            f"{g['group']:<8s} {mean:>7s} over {g['tasks_evaluated']}/{g['tasks_planned']} tasks{paper}{missing}{lost}"
        )
    t = results["timing"]
    print(
        f"{t['episodes']} episodes in {t['wall_seconds']} s; worker crashes: {t['worker_crashes']} "
        f"({t['episodes_rerun_after_crash']} episodes rerun, {t['episodes_lost']} lost); results in {args.out}"
    )
    if lost_text(results):
        print(lost_text(results))
    return 0


def _compare(args: argparse.Namespace) -> int:
    from midas.evaluate.compare import compare, compare_markdown

    text = compare_markdown(compare(args.runs, test=args.test))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
    sys.stdout.write(text)
    return 0


def add_eval_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register `eval` and `compare` on the `midas` command's subparsers."""
    p = add_verb(subparsers, "eval", "evaluate a policy on the benchmark's levels or suites")
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--checkpoint", help="a trained policy's checkpoint directory (midas.policy.load_policy)")
    who.add_argument("--policy", choices=["oracle", "random"], help="a reference policy: the ceiling or floor row")
    p.add_argument("--partition", default="all", help="L1|L2|L3|L4|all (the 42 task-levels) or a suite: icl|new|text")
    add_tasks(p, "all (every task of the partition), or a comma list of names or T-numbers, e.g. T1,T3", default="all")
    add_episodes(p, 100, "episodes per task and level (VIMA: 100; paper: 200); the defaults run 42 x 100 = 4,200")
    add_workers(p, 2, "worker processes, or Ray actors with --executor ray (0 = in this process)")
    add_executor(p)
    p.add_argument(
        "--envs-per-worker", type=int, default=4, help="envs each worker steps in lock-step (the policy batch)"
    )
    p.add_argument(
        "--out", required=True, help="folder for results.json/.md/.csv, plots/ and videos/ (rerun to resume)"
    )
    add_videos(p, 2, "GIFs of the first N episodes of each task")
    add_seed(p, None, "first evaluation seed (default: 10,000,000)", old="--seed-base")
    p.add_argument(
        "--allow-training-seeds",
        action="store_true",
        help="allow seeds below 10,000,000, where training data is drawn (recorded in results.json)",
    )
    p.add_argument("--pure-text", action="store_true", help="replace object images in every prompt by text")
    p.add_argument(
        "--backend", choices=["midas", "vima"], default="midas", help="vima = the original VIMA-Bench, if installed"
    )
    add_quiet(p)
    p.set_defaults(func=_eval)

    c = add_verb(subparsers, "compare", "compare result folders task by task")
    c.add_argument("runs", nargs="+", help="result folders (the first is the baseline)")
    c.add_argument(
        "--test", choices=["ztest", "overlap"], default="ztest", help="how to call a difference beyond noise"
    )
    c.add_argument("--out", default=None, help="also write the table to this markdown file")
    c.set_defaults(func=_compare)
