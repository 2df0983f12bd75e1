"""Scene facts a policy can notice, measured the same way on midas and on the original VIMA-Bench (issue 21).

    python benchmarks/scene_facts.py [--episodes-per-task 30]                # midas
    /path/to/vima-venv/bin/python benchmarks/scene_facts.py --sim vima    # the original, where it is importable

Per fact, the median over L1 seeds of T1 visual_manipulation (ground pixels, plate and ground brightness, base
heights by casting rays down on each base body) and T12 sweep_without_exceeding (object pixels of the bounds and
constraint prompt images and of the same objects in the top view). Heights are the highest (and for the bowl the
lowest) ray hit on the body, so they do not depend on where a simulator puts a body's origin. Only numbers cross
between the two simulators; nothing of the original is imported into midas."""

from __future__ import annotations

import argparse
import os
import sys
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_episodes_per_task

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pybullet as p

BASES = ("frame", "square", "bowl", "container")
SWEEP_ASSETS = ("bounds", "constraint")


def midas_episodes(task: str, n: int) -> Iterator[tuple[dict, dict, dict[int, str], int]]:
    """(obs, prompt_assets, body id -> shape name, pybullet client) for n L1 evaluation seeds of midas."""
    from midas.bench.env import MidasEnv
    from midas.contract import EVAL_SEED_BASE

    env = MidasEnv(task, "L1")
    try:
        for k in range(n):
            obs, _ = env.reset(seed=EVAL_SEED_BASE + k)
            yield obs, env.prompt_assets, {b: o.shape.name for b, o in env.world.objects.items()}, env.world.client
    finally:
        env.close()


def vima_episodes(task: str, n: int) -> Iterator[tuple[dict, dict, dict[int, str], int]]:
    """The same from the original package, through its public `make` and partition specs. Its end effectors and
    pose sampling act on pybullet client 0, so only one of its envs may live in a process: closed when done."""
    import vima_bench
    from vima_bench.tasks import PARTITION_TO_SPECS

    kwargs = PARTITION_TO_SPECS["test"]["placement_generalization"][task]
    env = vima_bench.make(
        task, modalities=["segm", "rgb"], task_kwargs=kwargs, seed=0, render_prompt=False,
        display_debug_window=False, hide_arm_rgb=True,
    )  # fmt: skip
    try:
        for k in range(n):
            env.seed(k)
            obs = env.reset()
            names = {int(b): info["obj_name"] for b, info in env.meta_info["obj_id_to_info"].items()}
            yield obs, env.prompt_assets, names, env.client_id
    finally:
        env.close()


def ray_heights(body: int, client: int) -> np.ndarray:
    """Heights of every ray hit on `body` over a 60 x 60 grid spanning its bounding box."""
    lo, hi = p.getAABB(body, physicsClientId=client)
    xs, ys = np.linspace(lo[0], hi[0], 60), np.linspace(lo[1], hi[1], 60)
    src = [[x, y, 1.0] for x in xs for y in ys]
    dst = [[x, y, -0.1] for x in xs for y in ys]
    hits = p.rayTestBatch(src, dst, physicsClientId=client)
    return np.array([h[3][2] for h in hits if h[0] == body])


def measure(episodes: Callable[[str, int], Iterator], n: int) -> dict[str, list[float]]:
    facts: dict[str, list[float]] = defaultdict(list)
    for obs, _, names, client in episodes("visual_manipulation", n):
        for view in ("top", "front"):
            seg, rgb = obs["segm"][view], obs["rgb"][view]
            facts[f"ground pixels, {view}"].append(int((seg == 0).sum()))
            facts[f"plate RGB, {view}"].append(float(rgb[:, seg == 1].mean()))
            if (seg == 0).any():
                facts[f"ground RGB, {view}"].append(float(rgb[:, seg == 0].mean()))
            facts[f"mean RGB, {view}"].append(float(rgb.mean()))
        for body, name in names.items():
            if name in BASES:
                zs = ray_heights(body, client)
                facts[f"{name} top (m)"].append(float(zs.max()))
                if name == "bowl":
                    facts["bowl floor (m)"].append(float(zs.min()))
    for obs, assets, names, _ in episodes("sweep_without_exceeding", n):
        for name in SWEEP_ASSETS:
            for view in ("top", "front"):
                facts[f"T12 {name} prompt pixels, {view}"].append(int((assets[name]["segm"][view] == 0).sum()))
        for body, name in names.items():
            if name in ("three-sided rectangle", "line"):
                facts[f"T12 {name} pixels, top view"].append(int((obs["segm"]["top"] == body).sum()))
    return facts


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sim", choices=("midas", "vima"), default="midas")
    add_episodes_per_task(ap, 30, "L1 seeds of each of T1 and T12")
    return ap


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    facts = measure(midas_episodes if args.sim == "midas" else vima_episodes, args.episodes_per_task)
    print(f"{'fact (' + args.sim + ')':44s} {'median':>9s} {'min':>9s} {'max':>9s} {'n':>4s}")
    for key in sorted(facts):
        v = np.asarray(facts[key])
        print(f"{key:44s} {np.median(v):9.4g} {v.min():9.4g} {v.max():9.4g} {len(v):4d}")


if __name__ == "__main__":
    main()
