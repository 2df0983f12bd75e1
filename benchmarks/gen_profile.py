"""Where `midas data generate`'s time goes, per task: one oracle episode through the generator's own per-episode
path (`midas.data.generate.run_episode`, then `ShardWriter.add` and, once per task, `close`), split into parts.

    python benchmarks/gen_profile.py [--episodes-per-task 10] [--tasks train] [--json OUT] [--cprofile OUT.pstats]

Every pybullet call and every stage function is wrapped by a timer that charges its *exclusive* time to a part
(a call inside another, e.g. a render inside a prompt image, goes to the inner part), so the parts add up to the
measured total. Parts:

  physics: action      simulated steps while a tool moves (pick_place / push)
  physics: settle      simulated steps of `World.settle` (after reset and after each action), with its speed checks
  render: obs          the two observation views per step (TinyRenderer + compositing the background)
  render: prompt       prompt images rendered in the studio (object and scene assets; memoised object images)
  assets               bodies, shapes, textures and resets (createMultiBody, loadTexture, resetSimulation, ...)
  sampling + rules     the rest of reset (pose sampling, task logic), the oracle, success checks, sim-step hooks
  obs copy             the generator's copies of every observation
  crops                `extract_objects` / `extract_prompt_asset` for the stored object-centric view
  hdf5 write           creating the group's datasets: gzip, fletcher32, chunking (h5py)
  hdf5 publish         `ShardWriter.close`: index, fsync, sha256 of the shard, rename (once per task's shard)
  other                everything not inside one of the above

Rates are contended whenever something else runs on the machine; compare shares, or before/after alternately."""

from __future__ import annotations

import argparse
import cProfile
import functools
import json
import os
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_episodes_per_task, add_json, add_tasks, task_names

os.environ.setdefault("OMP_NUM_THREADS", "1")

import pybullet

from midas.bench import camera, world
from midas.bench.env import MidasEnv
from midas.bench.partitions import LEVEL_TASKS
from midas.bench.tasks import base as task_base
from midas.data import generate as gen
from midas.data import writer as writer_mod

PARTS = (
    "physics: action",
    "physics: settle",
    "render: obs",
    "render: prompt",
    "assets",
    "sampling + rules",
    "obs copy",
    "crops",
    "hdf5 write",
    "hdf5 publish",
    "other",
)
ASSET_CALLS = (
    "createCollisionShape", "createVisualShape", "createMultiBody", "loadTexture", "changeVisualShape",
    "changeDynamics", "resetSimulation", "removeBody", "setTimeStep", "setGravity", "setPhysicsEngineParameter",
)  # fmt: skip


class Clock:
    """Exclusive time per part: a stack of open frames, each charged its elapsed time minus its children's."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.stack: list[list] = []  # [part, start, child_seconds]

    def context(self) -> list[str]:
        return [f[0] for f in self.stack]

    def enter(self, part: str) -> None:
        self.stack.append([part, time.perf_counter(), 0.0])

    def leave(self) -> None:
        part, start, child = self.stack.pop()
        elapsed = time.perf_counter() - start
        self.seconds[part] += elapsed - child
        if self.stack:
            self.stack[-1][2] += elapsed


CLOCK = Clock()


def _timed(fn, part):
    """`fn` charging its exclusive time to `part` (a string, or a function of the enclosing parts)."""

    @functools.wraps(fn)
    def wrapper(*a, **k):
        CLOCK.enter(part(CLOCK.context()) if callable(part) else part)
        try:
            return fn(*a, **k)
        finally:
            CLOCK.leave()

    return wrapper


def _physics_part(ctx: list[str]) -> str:
    if "physics: settle" in ctx:
        return "physics: settle"
    if "render: prompt" in ctx or "assets" in ctx:
        return ctx[-1]
    return "physics: action" if "physics: action" in ctx else "physics: settle"


def _render_part(ctx: list[str]) -> str:
    return "render: prompt" if "render: prompt" in ctx else "render: obs"


def install() -> None:
    """Wrap the calls once, for this process (module attributes, so every caller sees the wrappers)."""
    pybullet.stepSimulation = _timed(pybullet.stepSimulation, _physics_part)
    for name in ASSET_CALLS:
        setattr(pybullet, name, _timed(getattr(pybullet, name), "assets"))
    camera.render = _timed(camera.render, _render_part)
    world.World.render = _timed(world.World.render, _render_part)
    world.World.render_object_view = _timed(world.World.render_object_view, "render: prompt")
    world.World.settle = _timed(world.World.settle, "physics: settle")
    world.World.spawn = _timed(world.World.spawn, "assets")
    task_base.Scene.object_asset = _timed(task_base.Scene.object_asset, "render: prompt")
    task_base.Scene.scene_asset = _timed(task_base.Scene.scene_asset, "render: prompt")
    from midas.bench import primitives

    primitives.pick_place = _timed(primitives.pick_place, "physics: action")
    primitives.push = _timed(primitives.push, "physics: action")
    MidasEnv.reset = _timed(MidasEnv.reset, "sampling + rules")
    MidasEnv.oracle_action = _timed(MidasEnv.oracle_action, "sampling + rules")
    MidasEnv._validate = _timed(MidasEnv._validate, "sampling + rules")
    gen._copy_obs = _timed(gen._copy_obs, "obs copy")
    writer_mod.extract_objects = _timed(writer_mod.extract_objects, "crops")
    writer_mod.extract_prompt_asset = _timed(writer_mod.extract_prompt_asset, "crops")
    writer_mod._write_group = _timed(writer_mod._write_group, "hdf5 write")
    writer_mod.ShardWriter.close = _timed(writer_mod.ShardWriter.close, "hdf5 publish")


def profile_task(task: str, episodes: int, tmp: str, seed0: int = 0) -> dict:
    """`episodes` successful oracle episodes of `task` (train partition, seeds from `seed0` as a unit tries
    them) written to one shard, with the seconds of each part."""
    before = dict(CLOCK.seconds)
    t0 = time.perf_counter()
    CLOCK.enter("other")
    env = gen.resolve(gen.DEFAULT_ENV_FACTORY)(task, "train")
    w = writer_mod.ShardWriter(os.path.join(tmp, f"{task}.h5"), episodes)
    seed, made, tried = seed0, 0, 0
    while made < episodes:
        tried += 1
        try:
            ep = gen.run_episode(env, task, "train", seed)
        except gen.EnvSanityError:
            raise
        except Exception:
            ep = None
        seed += 1
        if ep is not None:
            w.add(ep)
            made += 1
    w.close()
    env.close()
    CLOCK.leave()
    total = time.perf_counter() - t0
    parts = {p: CLOCK.seconds.get(p, 0.0) - before.get(p, 0.0) for p in PARTS}
    return {"task": task, "episodes": made, "tried": tried, "seconds": total, "parts": parts}


def table(rows: list[dict]) -> str:
    head = ["task", "ms/ep", *PARTS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    tot = defaultdict(float)
    for r in rows:
        s = r["seconds"]
        cells = [r["task"], f"{1000 * s / r['episodes']:.0f}"]
        cells += [f"{100 * r['parts'][p] / s:.0f}%" for p in PARTS]
        lines.append("| " + " | ".join(cells) + " |")
        for p in PARTS:
            tot[p] += r["parts"][p]
        tot["_s"] += s
        tot["_n"] += r["episodes"]
    cells = ["all", f"{1000 * tot['_s'] / tot['_n']:.0f}"] + [f"{100 * tot[p] / tot['_s']:.0f}%" for p in PARTS]
    lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_episodes_per_task(ap, 10, "successful episodes per task")
    add_tasks(ap, "train", "comma list, or a partition name for its tasks")
    add_json(ap)
    ap.add_argument("--cprofile", default=None, help="also run under cProfile and dump the stats here")
    return ap


def main() -> None:
    args = parser().parse_args()
    tasks = list(LEVEL_TASKS[args.tasks]) if args.tasks in LEVEL_TASKS else task_names(args.tasks)
    install()
    prof = cProfile.Profile() if args.cprofile else None
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for task in tasks:
            if prof:
                prof.enable()
            rows.append(profile_task(task, args.episodes_per_task, tmp))
            if prof:
                prof.disable()
            print(f"{task}: {rows[-1]['seconds']:.1f} s", file=sys.stderr)
    if prof:
        prof.dump_stats(args.cprofile)
    print(table(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
