"""Simulator speed per task: ms per oracle episode (reset with prompt-asset rendering, every observation and every
step), ms per env step, and how much of it is rendering.

    python benchmarks/sim_speed.py [--episodes-per-task 50] [--tasks all]

Goal (issue 2): 10x faster than the original VIMA-Bench on this machine kind, i.e. T1 <= 100 ms and T4 <= 150 ms
per oracle episode, on one core. The original's figures (about 1.0 s for T1, 1.3-2 s for a 3-step episode) were
measured on the same machine kind and are printed as the reference column."""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_episodes_per_task, add_tasks, task_names

os.environ.setdefault("OMP_NUM_THREADS", "1")

from midas.bench import camera
from midas.bench.env import MidasEnv
from midas.bench.partitions import LEVEL_TASKS
from midas.bench.runner import run_episode
from midas.bench.tasks import TASK_NUMBERS, TASKS
from midas.contract import EVAL_SEED_BASE

ORIGINAL_MS = {"visual_manipulation": 1000.0, "rearrange": 1650.0}  # measured on this machine kind (issue 2)


class RenderTimer:
    """Wraps camera.render to count time spent rendering (observations and prompt images)."""

    def __init__(self) -> None:
        self.seconds, self.calls = 0.0, 0
        self._orig = camera.render

    def __enter__(self) -> RenderTimer:
        def timed(*a, **k):
            t = time.perf_counter()
            out = self._orig(*a, **k)
            self.seconds += time.perf_counter() - t
            self.calls += 1
            return out

        camera.render = timed
        return self

    def __exit__(self, *exc) -> None:
        camera.render = self._orig


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_episodes_per_task(ap, 50, "oracle episodes per task")
    add_tasks(ap, "all")
    return ap


def main() -> None:
    args = parser().parse_args()
    tasks = task_names(args.tasks, TASKS)
    print("ms/episode is wall time; cpu ms is this process's CPU time (robust to other load on the machine)")
    print(
        f"{'task':<28s}{'ms/episode':>11s}{'cpu ms':>8s}{'ms/step':>9s}{'render %':>9s}{'steps':>7s}{'success':>9s}{'orig ms':>9s}{'speed-up':>9s}"
    )
    for task in tasks:
        level = "L1" if task in LEVEL_TASKS["L1"] else "L4"
        env = MidasEnv(task, level)
        run_episode(env, EVAL_SEED_BASE - 1)  # warm caches (meshes, textures) once, as any long run would
        ep_ms, cpu_ms, step_ms, steps, wins = [], [], [], [], 0
        with RenderTimer() as rt:
            for s in range(args.episodes_per_task):
                c0 = time.process_time()
                r, _ = run_episode(env, EVAL_SEED_BASE + s)
                cpu_ms.append(1000 * (time.process_time() - c0))
                ep_ms.append(1000 * r.seconds)
                steps.append(r.steps)
                wins += r.success
            render_s = rt.seconds
        # per-step cost: time env.step alone on fresh episodes
        for s in range(min(args.episodes_per_task, 20)):
            env.reset(seed=EVAL_SEED_BASE + 1000 + s)
            a = env.oracle_action()
            if a is None:
                continue
            t = time.perf_counter()
            env.step(a)
            step_ms.append(1000 * (time.perf_counter() - t))
        env.close()
        med = statistics.median(ep_ms)
        orig = ORIGINAL_MS.get(task)
        render_pct = 100 * render_s / (sum(ep_ms) / 1000)
        print(f"T{TASK_NUMBERS[task]:<3d}{task:<24s}{med:>11.1f}{statistics.median(cpu_ms):>8.1f}{statistics.median(step_ms):>9.1f}{render_pct:>8.0f}%"
              f"{statistics.mean(steps):>7.2f}{100 * wins / args.episodes_per_task:>8.0f}%"
              f"{(f'{orig:.0f}' if orig else '-'):>9s}{(f'{orig / statistics.median(cpu_ms):.1f}x' if orig else '-'):>9s}")  # fmt: skip


if __name__ == "__main__":
    main()
