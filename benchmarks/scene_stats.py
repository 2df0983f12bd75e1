"""Does midas sample the scenes the original samples? The same statistics of each simulator's own episodes.

    python benchmarks/scene_stats.py [--tasks all] [--episodes-per-task 30] [--level L1] [--json FILE]

Twin episodes (`benchmarks/twins.py`) put the original's scenes into midas, so they can never show a kind of episode
that midas's own sampling never draws. This script compares the two samplers instead: each simulator resets its own
evaluation seeds (`EVAL_SEED_BASE + i`) and plays its own oracle, and the same statistics are read from both, only
from what a policy is given (`meta_info["obj_id_to_info"]`'s order, the prompt) and from where things are:

* **slots**: how many objects, and which slots (in `obj_id_to_info` order, the order of the policy's object tokens)
  hold fixed objects, e.g. `LFFFFFF` for an object and then six containers;
* **placeholders**: the prompt's placeholders by kind (object / scene);
* **picks** and **places**, per oracle step: which slot's object the pick lands on (the nearest loose object), and
  where that object lands: onto which slot's object (the nearest other object within `ONTO` of its centre after
  the step) or onto the table.

Printed per task: each statistic's most common values on each side and the total-variation distance between the
two distributions (0: the same, 1: disjoint); rows at or above `FLAG` are marked. Two of the original's sampling
rules that midas lacked were of this kind: T17's object in slot 0 (midas: 6) and T11's second moves onto an empty
spot (docs/benchmark.md, "Object order", "T11's moves"). Needs `vima_bench` (docs/evaluation.md); without it, one
line and exit 0."""

from __future__ import annotations

import argparse
import collections
import json
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_episodes_per_task, add_json, add_level, add_tasks, twin_tasks

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from midas.contract import EVAL_SEED_BASE, TASK_NUMBERS

ONTO = 0.05  # m: a held object landing this close to another object's centre is on (or in) it
PICKED = 0.1  # m: a pick point farther than this from every loose object picks nothing ("none")
FLAG = 0.3  # total-variation distance at which a statistic is marked as differing (30 episodes: noise ~0.15)


def positions(env: Any, sim: str) -> dict[int, tuple[np.ndarray, bool]]:
    """Each object's (xy, fixed) by body id, in `obj_id_to_info` order."""
    info = env.meta_info["obj_id_to_info"]
    if sim == "midas":
        return {b: (env.world.xy(b), bool(env.world.objects[b].fixed)) for b in info}
    import pybullet as p

    from midas.evaluate.vima_scene import link_origin

    raw = env.original
    out = {}
    for b in info:
        mass = p.getDynamicsInfo(b, -1, physicsClientId=raw.client_id)[0]
        out[b] = (np.asarray(link_origin(p, raw.client_id, b))[:2], mass == 0)
    return out


def episode_stats(env: Any, sim: str, seed: int) -> dict[str, str]:
    """One episode's statistics (each a short string), its oracle played to the end."""
    env.reset(seed=seed)
    where = positions(env, sim)
    slots = list(where)
    stats = {
        "slots": "".join("F" if fixed else "L" for _, fixed in where.values()),
        "placeholders": " ".join(sorted(a.get("placeholder_type", "?") for a in env.prompt_assets.values())),
    }
    for step in range(int(env.step_limit)):
        action = env.oracle_action()
        if action is None:
            break
        pick = np.asarray(action["pose0_position"], np.float64)[:2]
        loose = [(float(np.hypot(*(xy - pick))), k) for k, (xy, fixed) in enumerate(where.values()) if not fixed]
        dist, picked = min(loose) if loose else (np.inf, -1)
        picked = picked if dist <= PICKED else -1
        _, _, done, truncated, _ = env.step(action)
        where = positions(env, sim)
        stats[f"pick {step + 1}"] = f"slot {picked}" if picked >= 0 else "none"
        if picked >= 0:  # where the held object landed: onto the nearest other object, or the table
            landed = list(where.values())[picked][0]
            onto = [(float(np.hypot(*(xy - landed))), k) for k, (xy, _) in enumerate(where.values()) if k != picked]
            dist, target = min(onto) if onto else (np.inf, -1)
            stats[f"place {step + 1}"] = f"onto slot {target}" if dist <= ONTO else "table"
        if done or truncated:
            break
    assert list(where) == slots  # objects neither appear nor vanish during an episode
    return stats


def sampled(task: str, level: str, episodes: int, sim: str) -> Iterator[dict[str, str]]:
    if sim == "midas":
        from midas.bench.env import MidasEnv

        env: Any = MidasEnv(task, level)
    else:
        from midas.evaluate.backends import VimaBenchEnv

        env = VimaBenchEnv(task, level)
    try:
        for i in range(episodes):
            yield episode_stats(env, sim, EVAL_SEED_BASE + i)
    finally:
        env.close()


def total_variation(a: list[str], b: list[str]) -> float:
    ca, cb = collections.Counter(a), collections.Counter(b)
    return 0.5 * sum(abs(ca[k] / len(a) - cb[k] / len(b)) for k in set(ca) | set(cb))


def common(values: list[str], n: int = 3) -> str:
    return ", ".join(f"{v} {100 * c / len(values):.0f}%" for v, c in collections.Counter(values).most_common(n))


def compare(task: str, sides: dict[str, list[dict[str, str]]]) -> list[dict]:
    """Per statistic: both sides' most common values and their distance. A statistic one side lacks in some
    episodes (fewer oracle steps) counts those as "-"."""
    keys = dict.fromkeys(k for side in sides.values() for ep in side for k in ep)
    rows = []
    for key in keys:
        m = [ep.get(key, "-") for ep in sides["midas"]]
        v = [ep.get(key, "-") for ep in sides["vima"]]
        rows.append({"task": task, "stat": key, "midas": common(m), "original": common(v), "tv": total_variation(m, v)})
    return rows


def print_table(rows: list[dict]) -> None:
    print("| task | statistic | midas (most common) | original (most common) | distance |")
    print("|---|---|---|---|---|")
    for r in rows:
        mark = f"**{r['tv']:.2f}**" if r["tv"] >= FLAG else f"{r['tv']:.2f}"
        print(f"| T{TASK_NUMBERS[r['task']]} | {r['stat']} | {r['midas']} | {r['original']} | {mark} |")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_tasks(ap, "all")
    add_episodes_per_task(ap, 30, "each simulator's own evaluation seeds per task")
    add_level(ap)
    add_json(ap)
    return ap


def main() -> int:
    args = parser().parse_args()
    tasks = twin_tasks("scene_stats", args.tasks)
    if isinstance(tasks, int):
        return tasks
    from benchmarks.fidelity import chatter_to_stderr

    started, rows = time.perf_counter(), []
    with chatter_to_stderr():
        for task in tasks:
            sides = {sim: list(sampled(task, args.level, args.episodes_per_task, sim)) for sim in ("midas", "vima")}
            rows += compare(task, sides)
            print(f"  T{TASK_NUMBERS[task]}: {args.episodes_per_task} episodes a side", file=sys.stderr, flush=True)
    print(f"{args.episodes_per_task} episodes per task and simulator at {args.level} (seeds {EVAL_SEED_BASE} + i), "
          f"each its own oracle; {(time.perf_counter() - started) / 60:.1f} min. Distance: total variation, "
          f"bold at {FLAG} or more.\n")  # fmt: skip
    print_table(rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
