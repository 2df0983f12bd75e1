"""Shape frames: at the same yaw, does a shape lie the same way in both simulators?

    python benchmarks/shape_frames.py [--tasks T1,T2,T6,T7] [--scenes 20] [--level L1] [--bases] [--json FILE]

Twin scenes (`benchmarks/twins.py`, `midas.evaluate.vima_scene`) give every object of the original's scene to midas
with the original's yaw. That yaw means the same pose only if both simulators' meshes share a body frame: a letter
whose glyph reads along body +x in one and along +y in the other lies a quarter turn apart at every yaw, in the
scene and in the prompt's picture. This script measures it. For each loose object of each twin scene it casts rays
straight down on a grid in the object's own frame (`GRID`, 5 mm), once in the original at its yaw and, in midas, at
its yaw plus each candidate offset (`STEP_DEG`), and takes the offset whose hit pattern matches best (IoU of the
two footprints). `--bases` measures the fixed objects (containers, bowls, frames, pallets, pans) instead, on a
grid twice as wide (`HALF_BASES`). Printed per shape: objects seen, IoU at offset 0, the best offset (median over objects) and its
IoU, and the offsets within 0.02 IoU of the best (a symmetric shape matches at several). Needs `vima_bench`
importable (docs/evaluation.md); without it the script says so in one line and exits 0."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_json, add_level, add_tasks, twin_scenes, twin_tasks

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from midas.contract import TASK_NUMBERS

STEP_DEG = 5
HALF = 0.09  # m: the grid's half side, beyond the largest loose shape's half diagonal
HALF_BASES = 0.18  # m: beyond the largest base's (the pan with its handle, 0.294 m long)


def grid(half: float) -> np.ndarray:
    """Points 5 mm apart over the square of half side `half`, in the object's frame."""
    axis = np.arange(-half, half + 1e-9, 0.005)
    return np.stack(np.meshgrid(axis, axis), -1).reshape(-1, 2)


GRID = grid(HALF)
NEAR_BEST = 0.02  # IoU: offsets this close to the best one are listed as matching too


def footprint(client: int, body: int, centre: np.ndarray, yaw: float, points: np.ndarray = GRID) -> np.ndarray:
    """Which grid points (in the body frame turned by `yaw`, around `centre`) a ray straight down meets `body` at."""
    import pybullet as p

    c, s = np.cos(yaw), np.sin(yaw)
    world = centre + points @ np.array([[c, s], [-s, c]])
    hits = p.rayTestBatch(np.column_stack([world, np.full(len(world), 1.0)]).tolist(),
                          np.column_stack([world, np.full(len(world), -0.05)]).tolist(),
                          physicsClientId=client)  # fmt: skip
    return np.array([h[0] == body for h in hits])


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = (a | b).sum()
    return float((a & b).sum() / union) if union else 0.0


def measure_task(task: str, level: str, scenes: int, found: dict[str, list[dict]], bases: bool = False) -> None:
    import pybullet as p

    from midas.evaluate.vima_scene import link_origin

    points = grid(HALF_BASES) if bases else GRID
    for twin in twin_scenes(task, level, scenes):
        raw, world, spec = twin.vima.original, twin.midas.world, twin.spec
        for k, (vb, mb) in enumerate(zip(raw.meta_info["obj_id_to_info"], world.objects)):
            o = spec.objects[k]
            if o.fixed != bases:
                continue
            v_centre = np.asarray(link_origin(p, raw.client_id, vb))
            m_pos, m_yaw = world.pose(mb)
            v = footprint(raw.client_id, vb, v_centre, o.yaw, points)
            scores = [iou(v, footprint(world.client, mb, m_pos[:2], m_yaw + np.radians(d), points))
                      for d in range(0, 360, STEP_DEG)]  # fmt: skip
            found[o.shape].append({"task": task, "seed": twin.seed, "scores": scores})
        print(f"  T{TASK_NUMBERS[task]} scene {twin.index}: {sum(o.fixed == bases for o in spec.objects)} objects "
              "measured", file=sys.stderr, flush=True)  # fmt: skip


def print_table(found: dict[str, list[dict]]) -> None:
    print("| shape | objects | IoU at offset 0 | best offset (deg) | IoU there | offsets within 0.02 of the best |")
    print("|---|---|---|---|---|---|")
    for shape in sorted(found):
        rows = found[shape]
        mean = np.mean([r["scores"] for r in rows], axis=0)
        best = int(np.argmax(mean))
        near = [d * STEP_DEG for d in np.flatnonzero(mean >= mean[best] - NEAR_BEST)]
        near_text = ", ".join(str(d) for d in near) if len(near) <= 8 else f"{len(near)} of {len(mean)}"
        per_object = [int(np.argmax(r["scores"])) * STEP_DEG for r in rows]
        print(f"| {shape} | {len(rows)} | {mean[0]:.2f} | {best * STEP_DEG} (objects' median "
              f"{statistics.median(per_object):g}) | {mean[best]:.2f} | {near_text} |")  # fmt: skip


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_tasks(ap, "T1,T2,T6,T7", "VIMA tasks whose scenes supply the shapes")
    ap.add_argument("--scenes", type=int, default=20, help="twin scenes (seeds) per task")
    add_level(ap)
    ap.add_argument("--bases", action="store_true", help="measure the fixed objects instead of the loose ones")
    add_json(ap, "also write every object's IoU per offset here")
    return ap


def main() -> int:
    args = parser().parse_args()
    tasks = twin_tasks("shape_frames", args.tasks)
    if isinstance(tasks, int):
        return tasks
    from benchmarks.fidelity import chatter_to_stderr

    started, found = time.perf_counter(), defaultdict(list)
    with chatter_to_stderr():
        for task in tasks:
            measure_task(task, args.level, args.scenes, found, args.bases)
    print(f"{sum(len(v) for v in found.values())} {'fixed' if args.bases else 'loose'} objects of {len(tasks)} tasks x {args.scenes} twin scenes at "
          f"{args.level}, {(time.perf_counter() - started) / 60:.1f} min.\n")  # fmt: skip
    print_table(found)
    if args.json:
        Path(args.json).write_text(json.dumps(found, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
