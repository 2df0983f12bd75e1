"""Evaluation throughput: episodes per second per worker for a policy, and the projected time of the full protocol
(42 task-levels x 100 episodes) on 2 cores. Goal (issue 7): <= 20 minutes.

    python benchmarks/eval_speed.py [--policy random|oracle | CHECKPOINT | --preset 4M]
                                    [--episodes-per-task 10] [--envs-per-worker 4] [--json FILE]

`--preset 4M` times a freshly initialised MIDAS policy of that size (`midas.policy.PolicyRunner(Policy(preset(name)))`;
speed does not depend on the weights); when midas.policy cannot build one the script times the random policy and
says so.

It also prints how the worker's CPU time splits between the policy's calls and the simulator (the episode
records' `policy_cpu_seconds`). The projection uses each task's measured CPU seconds per episode (the worker's process time, env plus its share of
each batched policy call), weighted by how many levels evaluate it, so other jobs on a shared machine do not
inflate it; wall-clock figures are printed beside it. Tasks the benchmark does not implement yet are charged the
mean of the implemented ones (printed as an assumption)."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_checkpoint, add_episodes_per_task, add_json

os.environ.setdefault("OMP_NUM_THREADS", "1")

from midas.bench.partitions import LEVEL_TASKS
from midas.bench.tasks import TASK_NUMBERS, TASKS
from midas.evaluate.runner import evaluate

FULL_EPISODES = 100
CORES = 2
GOAL_MINUTES = 20.0


def untrained_preset_policy() -> object:
    """Worker-side factory for --preset (module level so spawned workers can import it; the preset travels in an
    environment variable because spawned workers inherit the environment)."""
    from midas.policy import Policy, PolicyRunner, preset

    return PolicyRunner(Policy(preset(os.environ["MIDAS_EVAL_SPEED_PRESET"])))


def resolve_policy(args: argparse.Namespace) -> tuple[object, str]:
    if args.checkpoint:
        return args.checkpoint, f"checkpoint {args.checkpoint}"
    if args.preset:
        os.environ["MIDAS_EVAL_SPEED_PRESET"] = args.preset
        try:
            untrained_preset_policy()
        except Exception as err:  # any reason the policy package cannot build it yet
            print(
                f"note: cannot build a {args.preset} MIDAS policy ({type(err).__name__}: {err}); timing the random policy instead"
            )
            return "random", f"random (fallback for preset {args.preset})"
        return untrained_preset_policy, f"untrained MIDAS {args.preset}"
    return args.policy, args.policy


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    who = ap.add_mutually_exclusive_group()
    who.add_argument("--policy", choices=["random", "oracle"], default="random")
    add_checkpoint(who, default=None, help="time this checkpoint instead of --policy")
    who.add_argument("--preset", default=None, help="e.g. 4M")
    add_episodes_per_task(ap, 10, "episodes per implemented task-level")
    ap.add_argument("--envs-per-worker", type=int, default=4)
    add_json(ap)
    return ap


def main() -> int:
    args = parser().parse_args()
    spec, label = resolve_policy(args)

    # One worker process over every implemented task-level: the per-worker rate, without the other core's load.
    one = evaluate(
        spec,
        "all",
        episodes_per_task=args.episodes_per_task,
        workers=1,
        envs_per_worker=args.envs_per_worker,
        videos_per_task=0,
    )
    two = evaluate(
        spec,
        "all",
        episodes_per_task=args.episodes_per_task,
        workers=2,
        envs_per_worker=args.envs_per_worker,
        videos_per_task=0,
    )
    per_task: dict[str, list[float]] = {}
    wall_task: dict[str, list[float]] = {}
    steps_task: dict[str, list[int]] = {}
    for e in one["episodes"]:
        per_task.setdefault(e["task"], []).append(e["cpu_seconds"])
        wall_task.setdefault(e["task"], []).append(e["seconds"])
        steps_task.setdefault(e["task"], []).append(e["steps"])
    sec = {t: statistics.mean(v) for t, v in per_task.items()}
    implemented_mean = statistics.mean(sec.values())
    full_levels = [(lvl, t) for lvl in ("L1", "L2", "L3", "L4") for t in LEVEL_TASKS[lvl]]
    missing = sorted({t for _, t in full_levels if t not in sec}, key=TASK_NUMBERS.__getitem__)
    cpu_seconds = sum(FULL_EPISODES * sec.get(t, implemented_mean) for _, t in full_levels)
    scaling = two["timing"]["episodes_per_second"] / one["timing"]["episodes_per_second"]
    projected_min = cpu_seconds / CORES / 60

    print(f"\npolicy: {label}; {args.episodes_per_task} episodes per task-level; envs per worker {args.envs_per_worker}; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")  # fmt: skip
    print(f"{'task':<32s}{'steps':>6s}{'CPU s/ep':>9s}{'wall s/ep':>10s}{'episodes/s (CPU)':>18s}")
    for t in sorted(sec, key=TASK_NUMBERS.__getitem__):
        print(f"T{TASK_NUMBERS[t]:<3d}{t:<28s}{statistics.mean(steps_task[t]):>6.1f}{sec[t]:>9.3f}"
              f"{statistics.mean(wall_task[t]):>10.3f}{1 / sec[t]:>18.2f}")  # fmt: skip
    policy_cpu = sum(e.get("policy_cpu_seconds", 0.0) for e in one["episodes"])
    total_cpu = sum(e["cpu_seconds"] for e in one["episodes"])
    print(
        f"CPU time split (1 worker): policy {100 * policy_cpu / total_cpu:.0f}%, simulator and runner "
        f"{100 * (1 - policy_cpu / total_cpu):.0f}%"
    )
    print(f"1 worker : {1 / statistics.mean(sec.values()):.2f} episodes/s per worker from CPU time (task mean); "
          f"{one['timing']['episodes_per_second']:.2f} episodes/s wall including worker start")  # fmt: skip
    print(f"2 workers: {two['timing']['episodes_per_second']:.2f} episodes/s wall; scaling x{scaling:.2f} "
          "(wall figures include each worker's policy build and any other load on the machine)")  # fmt: skip
    if missing:
        print(f"assumption: {len(missing)} tasks not implemented yet ({', '.join(f'T{TASK_NUMBERS[t]}' for t in missing)}) "
              f"are charged the implemented mean {implemented_mean:.3f} s/episode")  # fmt: skip
    print(f"projected full protocol (42 task-levels x {FULL_EPISODES}): {cpu_seconds / 60:.1f} CPU-minutes, "
          f"{projected_min:.1f} min on {CORES} cores (goal <= {GOAL_MINUTES:.0f} min: {'met' if projected_min <= GOAL_MINUTES else 'NOT met'})")  # fmt: skip
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"policy": label, "seconds_per_episode": sec, "one_worker": one["timing"], "two_workers": two["timing"],
                       "projected_minutes_2_cores": projected_min, "missing_tasks": missing, "implemented": sorted(TASKS)}, f, indent=1)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
