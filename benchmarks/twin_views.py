"""What the policy sees in twin scenes: the two simulators' observations of one scene, object by object.

    python benchmarks/twin_views.py [--tasks T16,T17] [--scenes 10] [--level L1]

For each scene (seed `EVAL_SEED_BASE + i`), the original is reset and its scene built in midas (as
benchmarks/twins.py does); both are stepped with the original's oracle, and after reset and after every step
each object's observation is measured on both sides from the segmentation and RGB of both views: its pixel area,
its bounding box (centre and size, in px), the mean RGB inside it (and, object by object, the largest gap
between the two sides' channel means), and its height (the highest point of it that a ray cast down finds, m). Objects
are paired by their order in `meta_info` (the scene description keeps it). Printed per task: medians over objects
and steps, split into the dragged object loose on the table, the dragged object inside a container (its
visible area there is what a policy must find), and the containers; then each side's area of the dragged object
in a container against its area loose. Needs `vima_bench` (docs/evaluation.md); without it, one line and exit 0."""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from dataclasses import dataclass, field
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_level, add_tasks, twin_scenes, twin_tasks

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from midas.contract import EVAL_SEED_BASE, TASK_NUMBERS, VIEWS

GROUPS = ("dragged, loose", "dragged, in a container", "containers")
IN_CONTAINER = 0.05  # m: the dragged object is "in" a fixed object whose centre is this close
# Rays 5 mm apart over +-3 cm around an object's centre: its top is the highest one that lands on it (a ray at
# the centre alone misses a ring; the box pybullet reports has a collision margin on top).
TOP_GRID = np.stack(np.meshgrid(*[np.linspace(-0.03, 0.03, 13)] * 2), -1).reshape(-1, 2)


@dataclass
class Look:
    """One object in one view of one simulator."""

    area: int
    centre: tuple[float, float]  # (row, col) of its box's middle; NaN when unseen
    box: tuple[int, int]  # (rows, cols) its box spans
    rgb: tuple[float, float, float]


def look(segm: np.ndarray, rgb: np.ndarray, body: int) -> Look:
    mask = segm == body
    if not mask.any():
        return Look(0, (float("nan"), float("nan")), (0, 0), (float("nan"),) * 3)
    rows, cols = np.nonzero(mask)
    img = rgb if rgb.shape[-1] == 3 else np.moveaxis(rgb, 0, -1)
    mean = img[mask].reshape(-1, 3).mean(0)
    return Look(int(mask.sum()), ((rows.min() + rows.max()) / 2, (cols.min() + cols.max()) / 2),
                (int(rows.max() - rows.min() + 1), int(cols.max() - cols.min() + 1)), tuple(float(v) for v in mean))  # fmt: skip


@dataclass
class Pairs:
    """Per group and view: (midas, original) looks, and (midas, original) heights."""

    looks: dict[tuple[str, str], list[tuple[Look, Look]]] = field(default_factory=dict)
    heights: dict[str, list[tuple[float, float]]] = field(default_factory=dict)

    def add(self, group: str, view: str, m: Look, v: Look) -> None:
        self.looks.setdefault((group, view), []).append((m, v))


def measure(vima, midas, spec, v_obs: dict, m_obs: dict, out: Pairs) -> None:
    import pybullet as p

    raw = vima.original
    v_bodies, m_bodies = list(raw.meta_info["obj_id_to_info"]), list(midas.world.objects)
    dragged = {s.object for s in spec.stages}
    fixed = [k for k, o in enumerate(spec.objects) if o.fixed]
    for k, (vb, mb) in enumerate(zip(v_bodies, m_bodies)):
        if k in dragged:
            xy = midas.world.xy(mb)
            inside = any(np.hypot(*(xy - midas.world.xy(m_bodies[j]))) < IN_CONTAINER for j in fixed)
            group = GROUPS[1] if inside else GROUPS[0]
        elif k in fixed:
            group = GROUPS[2]
        else:
            continue
        for view in VIEWS:
            m = look(np.asarray(m_obs["segm"][view]), np.asarray(m_obs["rgb"][view]), mb)
            v = look(np.asarray(v_obs["segm"][view]), np.asarray(v_obs["rgb"][view]), vb)
            out.add(group, view, m, v)
        grid = midas.world.xy(mb) + TOP_GRID
        m_ids, m_z = midas.world.rays_down(grid)
        v_hits = p.rayTestBatch([(x, y, 1.0) for x, y in grid], [(x, y, -0.05) for x, y in grid],
                                physicsClientId=raw.client_id)  # fmt: skip
        v_z = [h[3][2] for h in v_hits if h[0] == vb]
        m_top = float(m_z[m_ids == mb].max()) if (m_ids == mb).any() else float("nan")
        out.heights.setdefault(group, []).append((m_top, float(max(v_z)) if v_z else float("nan")))


def run_task(task: str, level: str, scenes: int) -> Pairs:
    pairs = Pairs()
    for twin in twin_scenes(task, level, scenes):
        vima, midas, spec = twin.vima, twin.midas, twin.spec
        measure(vima, midas, spec, twin.vima_obs, twin.midas_obs, pairs)
        for _ in range(int(vima.step_limit)):
            action = vima.oracle_action()
            if action is None:
                break
            v_obs, _, v_done, _, _ = vima.step(action)
            m_obs, _, m_done, _, _ = midas.step(action)
            measure(vima, midas, spec, v_obs, m_obs, pairs)
            if v_done or m_done:
                break
        print(f"  T{TASK_NUMBERS[task]} scene {twin.index}: measured", file=sys.stderr, flush=True)
    return pairs


def med(values: list[float]) -> float:
    values = [v for v in values if np.isfinite(v)]
    return statistics.median(values) if values else float("nan")


def print_task(task: str, pairs: Pairs) -> None:
    print(f"\nT{TASK_NUMBERS[task]} {task}: each cell is midas / original (medians over objects and steps)\n")
    print("| objects | view | n | area px | unseen % | box rows x cols | box centre offset px (row, col) | mean RGB "
          "| largest channel gap, same object |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for group in GROUPS:
        for view in VIEWS:
            items = pairs.looks.get((group, view), [])
            if not items:
                continue
            m_area, v_area = med([m.area for m, _ in items]), med([v.area for _, v in items])
            unseen = (
                100 * sum(m.area == 0 for m, _ in items) / len(items),
                100 * sum(v.area == 0 for _, v in items) / len(items),
            )
            box = [
                med([float(x.box[a]) for x in side])
                for side in ([m for m, _ in items], [v for _, v in items])
                for a in (0, 1)
            ]
            d_row = med([m.centre[0] - v.centre[0] for m, v in items])
            d_col = med([m.centre[1] - v.centre[1] for m, v in items])
            d_rgb = med([float(np.abs(np.subtract(m.rgb, v.rgb)).max()) for m, v in items])
            rgb = [np.round([med([x.rgb[c] for x in side]) for c in range(3)]).astype(int).tolist()
                   for side in ([m for m, _ in items], [v for _, v in items])]  # fmt: skip
            print(f"| {group} | {view} | {len(items)} | {m_area:.0f} / {v_area:.0f} | {unseen[0]:.0f} / {unseen[1]:.0f} "
                  f"| {box[0]:.0f}x{box[1]:.0f} / {box[2]:.0f}x{box[3]:.0f} | {d_row:+.1f}, {d_col:+.1f} "
                  f"| {rgb[0]} / {rgb[1]} | {d_rgb:.0f} |")  # fmt: skip
    print("\n| objects | top (m) |\n|---|---|")
    for group in GROUPS:
        h = pairs.heights.get(group, [])
        if h:
            print(f"| {group} | {med([m for m, _ in h]):.3f} / {med([v for _, v in h]):.3f} |")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_tasks(ap, "T16,T17")
    ap.add_argument("--scenes", type=int, default=10, help="twin scenes (seeds) per task")
    add_level(ap)
    return ap


def main() -> int:
    args = parser().parse_args()
    tasks = twin_tasks("twin_views", args.tasks)
    if isinstance(tasks, int):
        return tasks
    from benchmarks.fidelity import chatter_to_stderr

    with chatter_to_stderr():
        results = [(t, run_task(t, args.level, args.scenes)) for t in tasks]
    print(f"{args.scenes} scenes per task at {args.level} (seeds {EVAL_SEED_BASE} + i), the original's oracle "
          "stepped on both sides; observations after reset and after every step.")  # fmt: skip
    for task, pairs in results:
        print_task(task, pairs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
