"""Oracle success for every registered task at every level it is evaluated at, plus the "new" suite (T18-T21).

    python benchmarks/oracle_table.py [--episodes-per-task 200] [--tasks twist,follow_order] [--workers 2]

Prints one row per task x level: successes, steps per episode (min/mean/max, to compare with spec/vima-bench.md
§7) and wall-clock ms per episode. Seeds are the evaluation seeds (runner.EVAL_SEED_BASE + k). Every oracle must
reach 99 % at every level it is evaluated at; rows below that are flagged."""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_episodes_per_task, add_tasks, task_names
from midas.bench.partitions import LEVEL_TASKS, SUITE_PARTITION, SUITES
from midas.bench.tasks import TASKS

LEVELS = ("L1", "L2", "L3", "L4")
TARGET = 0.99


def table_rows(tasks: list[str] | None) -> list[tuple[str, str, str]]:
    """(task, partition, label) for registered tasks: each level's tasks, then the "new" suite at its partition."""
    rows = [(t, lv, lv) for lv in LEVELS for t in LEVEL_TASKS[lv] if t in TASKS]
    rows += [(t, SUITE_PARTITION["new"], "new") for t in SUITES["new"] if t in TASKS]
    return [r for r in rows if not tasks or r[0] in tasks]


def run_row(job: tuple[str, str, str, int]) -> dict:
    from midas.bench.env import MidasEnv
    from midas.bench.runner import run_episode
    from midas.contract import EVAL_SEED_BASE

    task, partition, label, episodes = job
    env = MidasEnv(task, partition)
    wins, steps, reasons = 0, [], {}
    t0 = time.perf_counter()
    try:
        for k in range(episodes):
            result, _ = run_episode(env, EVAL_SEED_BASE + k)
            wins += result.success
            steps.append(result.steps)
            if not result.success:
                reasons[result.reason] = reasons.get(result.reason, 0) + 1
    finally:
        env.close()
    ms = 1000 * (time.perf_counter() - t0) / episodes
    return {"task": task, "level": label, "wins": wins, "n": episodes, "steps": steps, "ms": ms, "reasons": reasons}


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_episodes_per_task(ap, 200, "oracle episodes per task x level")
    add_tasks(ap, "all", "comma list of tasks, or all (every registered task)")
    ap.add_argument("--workers", type=int, default=1, help="processes; one task x level row per job")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    jobs = [(t, p, label, args.episodes_per_task) for t, p, label in table_rows(task_names(args.tasks))]
    print(f"{'task':28s} {'level':5s} {'success':>12s} {'steps min/mean/max':>19s} {'ms/episode':>10s}", flush=True)
    below = 0
    with mp.Pool(args.workers) if args.workers > 1 else _Serial() as pool:
        for row in pool.imap(run_row, jobs):
            rate = row["wins"] / row["n"]
            s = row["steps"]
            flag = "" if rate >= TARGET else f"  <-- below 99 %: {row['reasons']}"
            below += rate < TARGET
            print(
                f"{row['task']:28s} {row['level']:5s} {row['wins']:5d}/{row['n']:<4d} {100 * rate:5.1f}% "
                f"{min(s):4d} {sum(s) / len(s):6.2f} {max(s):4d} {row['ms']:10.0f}{flag}",
                flush=True,
            )
    return 1 if below else 0


class _Serial:
    """`imap` in this process, so one worker needs no pool (and profiles and tracebacks stay readable)."""

    def __enter__(self) -> _Serial:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    @staticmethod
    def imap(fn, jobs):
        return map(fn, jobs)


if __name__ == "__main__":
    raise SystemExit(main())
