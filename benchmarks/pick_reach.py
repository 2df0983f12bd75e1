"""Pick reach: how far outside an object's top-view edge each simulator's suction still picks the object up.

    python benchmarks/pick_reach.py [--shapes block,shorter block,ring,round,letter A] [--directions +x,+y]
                                    [--step 0.5] [--max 8] [--repeats 1] [--sims midas,vima] [--detail]

Why: twin episodes (benchmarks/twins.py, docs/benchmark.md "Twin episodes") showed the original VIMA-Bench holding
objects that its oracle picks a few mm outside their edge, where midas's pick found only the table. How far the
original reaches, and whether that depends on the shape, its height or the direction, has to be measured to set
midas's pick to it; this script measures both simulators the same way, so the two columns can be compared.

How, on each side: one object alone, at its nominal size (each simulator's own size table), yaw 0, resting on the
table with its base at (0.5, -0.1) (`--repeats N`: also at N - 1 points within 5 mm of it, `placements`). Its edge
along a direction is the outermost point where a vertical ray from above, cast along the line from its base
position in that direction in 0.1 mm steps, hits it: collision geometry, with pybullet's margin, which is what both
a ray pick and a suction tip meet (so the two sides' edges differ by their margins). A pick is commanded at edge +
offset (negative offsets, inside the edge, are the control) with a place 0.2 m away in +y; the object counts as
held when its base moved more than 0.1 m (a pick that misses nudges it by mm at most). The world is restored
(pybullet `saveState` / `restoreState`) to the object at rest before every pick.

- midas: a `midas.bench.world.World` and `midas.bench.primitives.pick_place`, measured as it behaves (no constant
  read), so the column shows whatever pick rule is in the checkout.
- the original (when `vima_bench` is importable, docs/evaluation.md; otherwise one line says it is skipped): its
  own env (`vima_bench.make("visual_manipulation")`, re-seeded and reset for every placement, so the arm starts at
  home with its suction at rest, its objects removed, the object added by the task's `add_object_to_env`) and its
  suction pick-and-place primitive, `env.task.primitive(movej, movep, ee, pose0, pose1)`. From one restored state
  the outcome at an offset repeats exactly; from another start of the arm it can change (see `--repeats`). Its end
  effector acts on pybullet client 0, so it is built first. Its arm moves get MOVE_TIMEOUT of wall time instead of
  5 s, and picks that still time out are counted apart. Its columns also give the median miss of its arm: where
  the tip was, along the direction, when it first touched anything, minus where it was sent (the arm is driven by
  inverse kinematics; midas's tool goes exactly where it is sent).

Printed: per shape and direction, the largest offset at which a pick held, and "all held to": the largest offset
up to which every pick from the innermost control on held (the two differ where holding is not monotonic in the
offset). `--detail` adds, per offset, how many of the placements' picks held.

What it measured, and when: docs/benchmark.md, "Pick reach".
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pybullet as p

BASE_XY = (0.5, -0.1)
PLACE_DY = 0.2  # m: the place is this far from the pick, in +y
HELD_MOVE = 0.1  # m: a held object is carried about PLACE_DY; a missed one moves by mm
EDGE_STEP = 1e-4  # m between the rays that find the edge
DIRECTIONS = {"+x": (1.0, 0.0), "-x": (-1.0, 0.0), "+y": (0.0, 1.0), "-y": (0.0, -1.0)}
IDENTITY = (0.0, 0.0, 0.0, 1.0)
# s of wall time: the original gives each arm move 5 s of wall time, which a loaded machine runs out of in the middle
# of a pick (measured beside a training job: 2 of 42 picks); here it gets this much, and a timeout is counted apart.
MOVE_TIMEOUT = 60.0


@dataclass
class Row:
    shape: str
    direction: str
    edges: list[float] = field(default_factory=list)  # m from the base position, one per placement
    held: dict[float, list[bool]] = field(default_factory=dict)  # offset (mm) -> held, per pick that did not time out
    timeouts: int = 0  # picks that timed out (the original's arm)
    tip_miss: list[float] = field(default_factory=list)  # mm, the original only

    def largest(self) -> float | None:
        """The largest offset at which any placement's pick held."""
        return max((o for o, h in self.held.items() if any(h)), default=None)

    def held_to(self) -> float | None:
        """The largest offset up to which every pick held, from the innermost control out."""
        last = None
        for o in sorted(self.held):
            if not all(self.held[o]):
                break
            last = o
        return last


def edge_along(client: int, body: int, xy, d) -> float:
    """Distance from `xy` along `d` to the outermost point where a vertical ray hits `body`."""
    r = np.arange(0.0, 0.25, EDGE_STEP)
    pts = np.asarray(xy)[None, :] + r[:, None] * np.asarray(d)[None, :]
    src = [[x, y, 1.0] for x, y in pts]
    dst = [[x, y, -0.05] for x, y in pts]
    hits = [i for i, h in enumerate(p.rayTestBatch(src, dst, physicsClientId=client)) if h[0] == body]
    if not hits:
        raise RuntimeError(f"no ray hits body {body} along {d}")
    return float(r[max(hits)])


class MidasSide:
    name = "midas"

    def __init__(self) -> None:
        from midas.bench.world import World

        self.world = World()

    def add(self, shape: str, xy) -> int:
        from midas.bench.assets import get_shape, get_texture

        self.world.reset()
        spec = get_shape(shape)
        obj = self.world.spawn(spec, get_texture("red"), np.asarray(spec.size_low), tuple(xy))
        self.world.settle()
        return obj.body_id

    @property
    def client(self) -> int:
        return self.world.client

    def pick(self, xy) -> tuple[bool, None]:
        """Pick at `xy`, place PLACE_DY away: (timed out, the tip's xy at first touch); midas's tool cannot time
        out and goes where it is sent, so there is no miss to report."""
        from midas.bench.primitives import pick_place

        place = (xy[0], xy[1] + PLACE_DY)
        pick_place(self.world, np.asarray(xy), np.asarray(IDENTITY), np.asarray(place), np.asarray(IDENTITY))
        return False, None

    def close(self) -> None:
        self.world.close()


class VimaSide:
    name = "original"

    def __init__(self) -> None:
        import vima_bench

        self.env = vima_bench.make("visual_manipulation", modalities=["rgb", "segm"], seed=0)
        if self.env.client_id != 0:
            raise RuntimeError(f"the original got pybullet client {self.env.client_id}; its suction acts on client 0")
        self._touch: list = []

    @property
    def client(self) -> int:
        return self.env.client_id

    def add(self, shape: str, xy) -> int:
        from vima_bench.tasks.components.encyclopedia import ObjPedia, TexturePedia

        env = self.env
        env.seed(0)  # the same reset every time: the arm at home, its suction bodies at rest, the same body ids
        env.reset()
        ee, detect = env.ee, env.ee.detect_contact  # a new end effector every reset

        def detect_and_note() -> bool:  # where the tip is when it first touches anything
            touched = detect()
            if touched and not self._touch:
                self._touch.append(np.asarray(ee.cur_pose[0][:2]))
            return touched

        ee.detect_contact = detect_and_note
        move = type(env).movej.__get__(env)  # its own motion, with a longer wall-clock timeout (MOVE_TIMEOUT)
        env.movej = lambda targj, speed=0.01, timeout=MOVE_TIMEOUT: move(targj, speed, timeout)
        for cat in ("rigid", "fixed"):
            for b in env.obj_ids[cat]:
                p.removeBody(b, physicsClientId=env.client_id)
            env.obj_ids[cat].clear()
        entry = ObjPedia.lookup_object_by_name(shape).value
        size = tuple(float(s) for s in entry.size_range.low)
        pose = ((float(xy[0]), float(xy[1]), size[2] / 2), IDENTITY)
        body, _, _ = env.task.add_object_to_env(env, entry, TexturePedia.RED.value, size, pose=pose)
        if body is None:
            raise RuntimeError(f"the original could not load {shape!r}")
        for _ in range(240):
            p.stepSimulation(physicsClientId=env.client_id)
        return body

    def pick(self, xy) -> tuple[bool, np.ndarray | None]:
        """Pick at `xy`, place PLACE_DY away: (timed out, the tip's xy when it first touched anything)."""
        env = self.env
        self._touch.clear()
        pose0 = ((float(xy[0]), float(xy[1]), 0.0), IDENTITY)
        pose1 = ((float(xy[0]), float(xy[1]) + PLACE_DY, 0.0), IDENTITY)
        timeout, _ = env.task.primitive(env.movej, env.movep, env.ee, pose0, pose1)
        env.ee.release()
        return bool(timeout), (self._touch[0] if self._touch else None)

    def close(self) -> None:
        self.env.close()


def placements(n: int) -> list[np.ndarray]:
    """Where the object's base goes: BASE_XY, then n - 1 points within 5 mm of it (fixed seeds, the same on both
    sides), so that the arm comes down on the same offsets from slightly different places."""
    rng = np.random.default_rng(0)
    return [np.asarray(BASE_XY)] + [np.asarray(BASE_XY) + rng.uniform(-0.005, 0.005, 2) for _ in range(n - 1)]


def measure(side, shapes: list[str], directions: list[str], offsets_mm: list[float], repeats: int, log: Callable):
    rows = []
    for shape in shapes:
        for dname in directions:
            d = np.asarray(DIRECTIONS[dname])
            row = Row(shape, dname)
            for base in placements(repeats):
                body = side.add(shape, base)
                xy0 = np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=side.client)[0][:2])
                row.edges.append(edge_along(side.client, body, xy0, d))
                state = p.saveState(physicsClientId=side.client)
                for off in offsets_mm:
                    p.restoreState(stateId=state, physicsClientId=side.client)
                    target = xy0 + d * (row.edges[-1] + off / 1000.0)
                    timeout, touch = side.pick(target)
                    if timeout:
                        row.timeouts += 1
                        continue
                    now = np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=side.client)[0][:2])
                    row.held.setdefault(off, []).append(bool(np.linalg.norm(now - xy0) > HELD_MOVE))
                    if touch is not None:
                        row.tip_miss.append(float(np.dot(touch - target, d)) * 1000.0)
                p.removeState(state, physicsClientId=side.client)
            rows.append(row)
            log(
                f"  {side.name}: {shape} {dname} largest held {fmt(row.largest())} mm, all held to {fmt(row.held_to())}"
            )
    return rows


def fmt(v: float | None) -> str:
    return "none" if v is None else f"{v:+.1f}"


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--shapes", default="block,shorter block,ring,round,letter A")
    ap.add_argument("--directions", default="+x,+y", help="any of +x,-x,+y,-y")
    ap.add_argument("--inside", type=float, default=2.0, help="mm: the controls start this far inside the edge")
    ap.add_argument("--step", type=float, default=0.5, help="mm between offsets")
    ap.add_argument("--max", type=float, default=8.0, help="mm: the largest offset beyond the edge")
    ap.add_argument("--repeats", type=int, default=1, help="placements of each object (see `placements`)")
    ap.add_argument("--sims", default="midas,vima")
    ap.add_argument("--detail", action="store_true", help="print every offset's outcome")
    return ap


def main() -> None:
    args = parser().parse_args()
    shapes = [s.strip() for s in args.shapes.split(",") if s.strip()]
    directions = [d.strip() for d in args.directions.split(",")]
    bad = [d for d in directions if d not in DIRECTIONS]
    if bad:
        sys.exit(f"unknown direction(s) {bad}; use {', '.join(DIRECTIONS)}")
    n = int(round((args.max + args.inside) / args.step))
    offsets = [round(-args.inside + k * args.step, 3) for k in range(n + 1)]
    sims = args.sims.split(",")

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    results: dict[str, list[Row]] = {}
    seconds: dict[str, float] = {}
    # The original first: its end effector acts on pybullet client 0, which must still be free.
    if "vima" in sims:
        try:
            side = VimaSide()
        except Exception as err:  # ImportError, or a broken install: one line, and midas alone
            print(f"original: skipped ({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})")
        else:
            t0 = time.perf_counter()
            results["original"] = measure(side, shapes, directions, offsets, args.repeats, log)
            seconds["original"] = time.perf_counter() - t0
            side.close()
    if "midas" in sims:
        side = MidasSide()
        t0 = time.perf_counter()
        results["midas"] = measure(side, shapes, directions, offsets, args.repeats, log)
        seconds["midas"] = time.perf_counter() - t0
        side.close()

    names = [s for s in ("midas", "original") if s in results]
    if not names:
        return
    print(
        f"\noffsets {offsets[0]:+.1f} to {offsets[-1]:+.1f} mm beyond the edge, step {args.step} mm, "
        f"{args.repeats} placement(s) per shape and direction; " + ", ".join(f"{s} {seconds[s]:.0f} s" for s in names)
    )
    head = "| shape | direction | " + " | ".join(
        f"{s} edge (m) | {s} largest held (mm) | {s} all held to (mm)" for s in names
    )
    if "original" in names:
        head += " | original arm miss at touch, median (mm) | original picks timed out"
    print(head + " |")
    print("|" + "---|" * head.count("|"))
    by = {s: {(r.shape, r.direction): r for r in results[s]} for s in names}
    for shape in shapes:
        for dname in directions:
            cells = []
            for s in names:
                r = by[s][(shape, dname)]
                cells += [f"{statistics.median(r.edges):.4f}", fmt(r.largest()), fmt(r.held_to())]
            if "original" in names:
                r = by["original"][(shape, dname)]
                cells += [f"{statistics.median(r.tip_miss):+.1f}" if r.tip_miss else "-", str(r.timeouts)]
            print(f"| {shape} | {dname} | " + " | ".join(cells) + " |")
    if args.detail:
        print(
            f"\npicks held of {args.repeats} per offset ('-': every pick timed out), offsets "
            + " ".join(f"{o:+g}" for o in offsets)
        )
        for s in names:
            for r in results[s]:
                marks = "".join(str(sum(r.held[o])) if o in r.held else "-" for o in offsets)
                print(f"{s:8} {r.shape:14} {r.direction}  {marks}")


if __name__ == "__main__":
    main()
