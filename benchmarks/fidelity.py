"""How close midas.bench is to the original VIMA-Bench, task by task, measured on both simulators for the same seeds.

    python benchmarks/fidelity.py [--episodes-per-task 10] [--tasks all]

Needs the original package (`vima_bench`) importable beside midas; without it the script says so in one line and
exits 0 (CI has no copy of the original; docs/evaluation.md says how to install one). For each VIMA task at L1,
and the four L4-only tasks at L4, it runs `--episodes-per-task` oracle episodes on each simulator, alternating the two in one
process (so load from other jobs hits both alike and the CPU-time ratio stays fair), and compares:

- the prompt template: the words that every prompt of the task has and the placeholder names it uses
  (`template_match`);
- the scene at reset, over every object the task placed (containers and zones included): the number of objects,
  the median extent (the larger side of its xy AABB, in m; an object name that has no collision shape on either
  side, like the original's sweep zones, is left out of both), the median area in the top view (segmentation
  pixels), and the range of base positions;
- the oracle: its success rate and the median CPU time of an episode (reset, prompt images, every step).

The original runs through the evaluator's own adapter (`midas.evaluate.backends.VimaBenchEnv`: its reset retry,
its oracle stepping), so what is compared is what `midas eval --backend vima` runs. The original's end effectors
act on pybullet client 0, so each task's VIMA env is built before the midas env, while client 0 is free."""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_episodes_per_task, add_tasks, task_names

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from midas.bench.runner import Rollout
from midas.contract import EVAL_SEED_BASE, LEVEL_TASKS, TASK_NUMBERS, VIMA_TASKS

TOKEN = re.compile(r"\{[^}]+\}|[A-Za-z]+|\d+|[^\sA-Za-z\d]")


@dataclass
class Side:
    """One simulator's measurements for one task, over the seeds."""

    prompts: list[str] = field(default_factory=list)
    counts: list[int] = field(default_factory=list)
    extents: list[tuple[str, float]] = field(default_factory=list)
    visual_only: set[str] = field(default_factory=set)
    areas: list[int] = field(default_factory=list)
    xs: list[float] = field(default_factory=list)
    ys: list[float] = field(default_factory=list)
    wins: int = 0
    cpu: list[float] = field(default_factory=list)
    shapes: dict[str, list[tuple[float | None, int]]] = field(default_factory=dict)  # name -> (extent, top px)

    def add_scene(self, prompt: str, segm_top: np.ndarray, objects: dict[int, tuple[str, float | None, Any]]) -> None:
        """`objects`: body id -> (name, extent in m or None for a body without collision geometry, base xy), for
        every object the task placed."""
        self.prompts.append(prompt)
        self.counts.append(len(objects))
        for body, (name, extent, xy) in objects.items():
            if extent is None:
                self.visual_only.add(name)
            else:
                self.extents.append((name, extent))
            self.areas.append(int((segm_top == body).sum()))
            self.shapes.setdefault(name, []).append((extent, self.areas[-1]))
            self.xs.append(float(xy[0]))
            self.ys.append(float(xy[1]))


def xy_extent(lo: Any, hi: Any) -> float | None:
    """The larger side of an AABB's footprint; None when pybullet reports a point-sized box, which it does for a
    body with no collision shape (the original's sweep zones and lines are visual only)."""
    extent = float(max(hi[0] - lo[0], hi[1] - lo[1]))
    return extent if extent > 0.005 else None


def template(prompts: list[str]) -> tuple[set[str], set[str], set[str]]:
    """(words in every prompt, words in any prompt, placeholder names in any prompt); numbers read as one word,
    "#", since angles are drawn per seed."""
    tokens = [{"#" if t.isdigit() else t for t in TOKEN.findall(p)} for p in prompts]
    words = [{t for t in ts if not t.startswith("{")} for ts in tokens]
    return set.intersection(*words), set.union(*words), set().union(*(ts - w for ts, w in zip(tokens, words)))


def template_match(midas: list[str], vima: list[str]) -> str:
    """ "same", or the differences: "-w" for a word every original prompt has and some midas prompt lacks, "+w" for
    a word every midas prompt has and no original prompt has, and the placeholder names only one side uses.
    Words drawn per seed (textures, novel nouns, counts) are in neither set, whatever their share."""
    (m_fixed, _, m_slots), (v_fixed, v_any, v_slots) = template(midas), template(vima)
    extra, missing = (m_fixed - v_any) | (m_slots - v_slots), (v_fixed - m_fixed) | (v_slots - m_slots)
    if not extra and not missing:
        return "same"
    return " ".join([f"+{t}" for t in sorted(extra)] + [f"-{t}" for t in sorted(missing)])


def run_oracle(env: Any, seed: int, measure: Callable[[dict], None]) -> tuple[bool, float]:
    """One oracle episode through the benchmark's rollout rule; `measure` sees the first observation. Returns
    (success, CPU seconds of the episode, measuring left out)."""
    c0 = time.process_time()
    obs, _ = env.reset(seed=seed)
    spent = time.process_time() - c0
    measure(obs)
    c0 = time.process_time()
    rollout = Rollout(env, int(env.step_limit))
    success = False
    while True:
        action = env.oracle_action()
        if action is None:
            break
        obs, ended = rollout.step(action)
        if ended is not None:
            success = ended[0] == "success"
            break
    return success, spent + time.process_time() - c0


def measure_vima(env: Any, side: Side) -> Callable[[dict], None]:
    import pybullet as p

    def measure(obs: dict) -> None:
        raw = env.original
        objects = {}
        for body, info in raw.meta_info["obj_id_to_info"].items():
            lo, hi = p.getAABB(body, physicsClientId=raw.client_id)
            xy = p.getBasePositionAndOrientation(body, physicsClientId=raw.client_id)[0][:2]
            objects[int(body)] = (str(info["obj_name"]), xy_extent(lo, hi), xy)
        side.add_scene(env.prompt, np.asarray(obs["segm"]["top"]), objects)

    return measure


def measure_midas(env: Any, side: Side) -> Callable[[dict], None]:
    def measure(obs: dict) -> None:
        objects = {}
        for body, info in env.meta_info["obj_id_to_info"].items():
            objects[int(body)] = (str(info["obj_name"]), xy_extent(*env.world.aabb(body)), env.world.xy(body))
        side.add_scene(env.prompt, np.asarray(obs["segm"]["top"]), objects)

    return measure


def merged_shapes(sides: list[Side]) -> dict[str, list[tuple[float | None, int]]]:
    """Every (extent, top-view px) per object name over the tasks of one simulator."""
    seen: dict[str, list[tuple[float | None, int]]] = {}
    for side in sides:
        for name, items in side.shapes.items():
            seen.setdefault(name, []).extend(items)
    return seen


def object_medians(sides: list[Side]) -> dict[str, float]:
    """Median top-view pixels per object name over every task of one simulator."""
    return {name: median([float(a) for _, a in items]) for name, items in merged_shapes(sides).items()}


def same_objects(original: Side, midas: Side, midas_object: dict[str, float]) -> float:
    """The task's area ratio with both simulators showing the original's objects: midas's median for every object
    the original placed (this task's when midas placed that object here too, else over every task; the sweeps
    scale their rectangle and line per task), summed, over the original's areas. The two simulators draw other
    objects for the same seed, so a task's plain median also moves with which shapes came up; this one does not."""
    ours = theirs = 0.0
    for name, items in original.shapes.items():
        here = [float(a) for _, a in midas.shapes.get(name, [])]
        if here or name in midas_object:
            ours += (median(here) if here else midas_object[name]) * len(items)
            theirs += sum(a for _, a in items)
    return ours / theirs if theirs else float("nan")


def median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


def span(values: list[float]) -> str:
    return f"{min(values):.2f}..{max(values):.2f}" if values else "-"


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_episodes_per_task(ap, 10, "oracle episodes per task on each simulator")
    add_tasks(ap, "all", "comma list of VIMA tasks, or all")
    return ap


def main() -> int:
    args = parser().parse_args()
    try:
        with chatter_to_stderr():
            import vima_bench  # noqa: F401
    except ImportError as err:
        print(f"fidelity: the original VIMA-Bench (`vima_bench`) is not importable here ({err}); nothing to compare")
        return 0
    cells = [(t, "L1") for t in LEVEL_TASKS["L1"]] + [(t, "L4") for t in LEVEL_TASKS["L4"]]
    wanted = set(task_names(args.tasks, VIMA_TASKS))
    cells = [(t, lv) for t, lv in cells if t in VIMA_TASKS and t in wanted]
    cells.sort(key=lambda c: (c[1], TASK_NUMBERS[c[0]]))
    t_start = time.perf_counter()
    with chatter_to_stderr():
        rows = [compare(task, level, args.episodes_per_task) for task, level in cells]
    minutes = (time.perf_counter() - t_start) / 60
    print_tables(rows, args.episodes_per_task, minutes)
    return 0


@contextlib.contextmanager
def chatter_to_stderr() -> Iterator[None]:
    """Send file descriptor 1 to stderr meanwhile: the original and pybullet print from C and Python as they
    load and sample, and stdout is kept for the tables."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def compare(task: str, level: str, seeds: int) -> tuple[str, str, Side, Side]:
    """Both simulators on one task, seed by seed."""
    from midas.bench.env import MidasEnv
    from midas.evaluate.backends import VimaBenchEnv

    vima_env = VimaBenchEnv(task, level)  # built at its first reset, before the midas env: it gets client 0
    midas_env = None
    m, v = Side(), Side()
    for i in range(seeds):
        seed = EVAL_SEED_BASE + i
        ok, cpu = run_oracle(vima_env, seed, measure_vima(vima_env, v))
        v.wins, v.cpu = v.wins + ok, [*v.cpu, cpu]
        if midas_env is None:
            midas_env = MidasEnv(task, level)
        ok, cpu = run_oracle(midas_env, seed, measure_midas(midas_env, m))
        m.wins, m.cpu = m.wins + ok, [*m.cpu, cpu]
    vima_env.close()
    if midas_env is not None:
        midas_env.close()
    print(f"  T{TASK_NUMBERS[task]} {task} {level}: done", file=sys.stderr, flush=True)
    return task, level, m, v


def print_tables(rows: list[tuple[str, str, Side, Side]], seeds: int, minutes: float) -> None:
    print(f"{seeds} seeds per task ({EVAL_SEED_BASE} + i) on each simulator, alternated in one process; "
          f"{minutes:.1f} min in all. Each cell is midas / original.\n")  # fmt: skip
    m_object = object_medians([m for _, _, m, _ in rows])
    print("| task | level | prompt template | objects | extent (m) | top-view px | ratio | same objects | x range "
          "| y range |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for task, level, m, v in rows:
        skip = m.visual_only | v.visual_only  # compared on neither side, so both medians cover the same objects
        m_ext, v_ext = ([e for name, e in side.extents if name not in skip] for side in (m, v))
        ratio = median(m.areas) / median(v.areas) if v.areas and median(v.areas) else float("nan")
        print(f"| T{TASK_NUMBERS[task]} {task} | {level} | {template_match(m.prompts, v.prompts)} "
              f"| {median(m.counts):g} / {median(v.counts):g} | {median(m_ext):.3f} / {median(v_ext):.3f} "
              f"| {median(m.areas):.0f} / {median(v.areas):.0f} | {ratio:.2f} | {same_objects(v, m, m_object):.2f} "
              f"| {span(m.xs)} / {span(v.xs)} | {span(m.ys)} / {span(v.ys)} |")  # fmt: skip
    print("\n| task | level | oracle success % | CPU s / episode | original / midas |")
    print("|---|---|---|---|---|")
    total_m = total_v = 0.0
    for task, level, m, v in rows:
        total_m, total_v = total_m + sum(m.cpu), total_v + sum(v.cpu)
        print(f"| T{TASK_NUMBERS[task]} {task} | {level} | {100 * m.wins / seeds:.0f} / {100 * v.wins / seeds:.0f} "
              f"| {median(m.cpu):.3f} / {median(v.cpu):.3f} | {median(v.cpu) / median(m.cpu):.1f}x |")  # fmt: skip
    print(f"\nAll episodes: {total_m:.1f} s CPU on midas, {total_v:.1f} s on the original: "
          f"{total_v / total_m:.1f}x.")  # fmt: skip
    print_shapes(rows)


def print_shapes(rows: list[tuple[str, str, Side, Side]]) -> None:
    """The scene medians again, object by object name over every task run: a task's median mixes its shapes, so
    this is the table that says which mesh is off and by how much (the area ratio's square root is the linear
    factor). Names seen on one simulator only are left out."""
    m_shapes = merged_shapes([m for _, _, m, _ in rows])
    v_shapes = merged_shapes([v for _, _, _, v in rows])
    print("\n| object | seen | extent (m) | top-view px | px ratio | linear |")
    print("|---|---|---|---|---|---|")
    for name in sorted(set(m_shapes) & set(v_shapes)):
        m_seen, v_seen = m_shapes[name], v_shapes[name]
        m_ext = [e for e, _ in m_seen if e is not None]
        v_ext = [e for e, _ in v_seen if e is not None]
        m_px, v_px = median([a for _, a in m_seen]), median([a for _, a in v_seen])
        ratio = m_px / v_px if v_px else float("nan")
        print(f"| {name} | {len(m_seen)} / {len(v_seen)} | {median(m_ext):.3f} / {median(v_ext):.3f} "
              f"| {m_px:.0f} / {v_px:.0f} | {ratio:.2f} | {ratio ** 0.5:.2f} |")  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
