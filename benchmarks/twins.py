"""Twin episodes: one scene in both simulators, stepped with the same actions, compared step by step.

    python benchmarks/twins.py [--tasks all|T1,T16,...] [--scenes 20] [--level L1] [--json FILE]
    python benchmarks/twins.py --from-json FILE [FILE ...]      # the table of saved runs

For each task and scene (seed `EVAL_SEED_BASE + i`), the original VIMA-Bench is reset through the evaluator's
adapter (`midas.evaluate.backends.VimaBenchEnv`) and its scene is read (`scene_description`); midas builds that
scene (`MidasEnv.reset(options={"scene": spec})`, `midas.bench.twin`). Both are then stepped with five action
sequences: the original's oracle (stepped as its scripts do, `skip_oracle=False`; midas gets the same actions)
and four perturbations of it, each a fresh reset of the same scene on both sides:
- wrong object: the first pick at another object (a distractor, else another loose object);
- wrong container: the first place on a fixed object that is not the first goal's target;
- skipped step: the oracle's sequence without its first action;
- out of workspace: the first place on the workspace's edge, so that the object's centre lands outside it
  (`out_of_workspace_place`).
At every step the outcome (success, failure, continue, or the original's 'ended': its episode stopped by an
arm timeout) is compared; an episode agrees when every step's does.
Printed: per task, episodes that agree (all, and per sequence), and the median and largest distance between an
object's final place on the two sides. Tasks whose scene cannot be described (the zone-judged sweeps, tasks with
no builder) are listed with the reason. Needs `vima_bench` importable (docs/evaluation.md); without it the
script says so in one line and exits 0."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import TwinScene, add_json, add_level, add_tasks, twin_scenes, twin_tasks

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from midas.contract import ACTION_HIGH, ACTION_LOW, EVAL_SEED_BASE, TASK_NUMBERS

OUTSIDE_BY = 0.01  # m: the out-of-workspace place puts the object's centre at least this far past the edge
SEQUENCES = ("oracle", "wrong object", "wrong container", "skipped step", "out of workspace")
Action = dict[str, np.ndarray]
# The rollout's end reasons as outcomes: the step limit is not the task's verdict, so it reads as continue (the
# original's adapter truncates there too, outside its `done`).
MIDAS_OUTCOME = {"success": "success", "task failure": "failure", "step limit": "continue", "terminated": "failure"}


@dataclass
class Episode:
    sequence: str
    vima: list[str]
    midas: list[str]
    drift: float  # m: the largest distance between an object's final xy on the two sides

    @property
    def agrees(self) -> bool:
        return self.vima == self.midas


@dataclass
class TaskResult:
    task: str
    episodes: list[Episode] = field(default_factory=list)
    skipped: str = ""


def outcome(info: dict, done: bool) -> str:
    """The original's step as an outcome; "ended" is its `done` without success or failure, which its env gives
    when the arm's motion times out (e.g. a pick that finds nothing to hold)."""
    if info.get("success"):
        return "success"
    return "failure" if info.get("failure") else "ended" if done else "continue"


def with_pose(action: Action, key: str, xy: Any) -> Action:
    out = {k: np.array(v, np.float32) for k, v in action.items()}
    out[key] = np.asarray(xy, np.float32)
    return out


def variants(spec: Any, oracle: list[Action]) -> dict[str, list[Action]]:
    """The perturbed sequences of `oracle` for this scene; one that the scene has no material for is left out."""
    out: dict[str, list[Action]] = {}
    if not oracle:
        return out
    first = spec.stages[0] if spec.stages else None
    loose = [k for k, o in enumerate(spec.objects) if not o.fixed and (first is None or k != first.object)]
    loose.sort(key=lambda k: spec.objects[k].role != "distractor")
    if loose:
        out["wrong object"] = [with_pose(oracle[0], "pose0_position", spec.objects[loose[0]].position[:2]), *oracle[1:]]
    fixed = [k for k, o in enumerate(spec.objects) if o.fixed and (first is None or k != first.target)]
    if fixed:
        out["wrong container"] = [with_pose(oracle[0], "pose1_position", spec.objects[fixed[0]].position[:2]),
                                  *oracle[1:]]  # fmt: skip
    if len(oracle) >= 2:
        out["skipped step"] = oracle[1:]
    outside = out_of_workspace_place(spec, oracle[0])
    if outside is not None:
        out["out of workspace"] = [with_pose(oracle[0], "pose1_position", outside), *oracle[1:]]
    return out


def out_of_workspace_place(spec: Any, action: Action) -> np.ndarray | None:
    """A place point on the workspace's edge that puts the first goal's object `OUTSIDE_BY` or more beyond it.

    Actions cannot leave the workspace (its box is the action box), but the object hangs off the suction point
    by the pick's offset: placing on the edge that the offset points across lands its centre outside. None when
    the pick is too close to the object's centre for that (the centre would land on the edge itself, where
    the two simulators' last millimetre decides)."""
    if not spec.stages:
        return None
    centre = np.asarray(spec.objects[spec.stages[0].object].position[:2])
    offset = centre - np.asarray(action["pose0_position"], np.float64)
    place = np.asarray(action["pose1_position"], np.float64).copy()
    axis = int(np.argmax(np.abs(offset)))
    if abs(offset[axis]) < OUTSIDE_BY:
        return None
    place[axis] = ACTION_HIGH[axis] if offset[axis] > 0 else ACTION_LOW[axis]
    return place


def final_xy_vima(vima: Any) -> list[np.ndarray]:
    import pybullet as p

    from midas.evaluate.vima_scene import link_origin

    raw = vima.original
    return [np.asarray(link_origin(p, raw.client_id, b)) for b in raw.meta_info["obj_id_to_info"]]


def run_pair(twin: TwinScene, actions: list[Action] | None) -> tuple[Episode, list]:
    """One twin episode; `actions` None runs the original's oracle live and hands its actions to midas. Returns
    the episode and the actions stepped."""
    from midas.bench.runner import Rollout

    twin.replay()
    vima, midas = twin.vima, twin.midas
    rollout = Rollout(midas, int(vima.step_limit))
    v_out, m_out, stepped = [], [], []
    k = 0
    while len(stepped) < vima.step_limit:
        if actions is None:
            action = vima.oracle_action()
        else:
            action = actions[k] if k < len(actions) else None
        k += 1
        if action is None:
            break
        stepped.append(action)
        _, _, done, trunc, info = vima.step(action)
        v_out.append(outcome(info, done))
        _, ended = rollout.step(action)
        m_out.append(MIDAS_OUTCOME[ended[0]] if ended is not None else "continue")
        if done or ended is not None:
            break
    m_xy = [midas.world.xy(b) for b in midas.world.objects]
    drift = max((float(np.hypot(*(a - b))) for a, b in zip(m_xy, final_xy_vima(vima))), default=0.0)
    return Episode("", v_out, m_out, drift), stepped


def run_task(task: str, level: str, scenes: int, log: Callable[[str], None]) -> TaskResult:
    from midas.errors import ConfigError

    result, built = TaskResult(task), 0
    try:
        for twin in twin_scenes(task, level, scenes):
            first = len(result.episodes)
            episode, oracle = run_pair(twin, None)
            episode.sequence = "oracle"
            result.episodes.append(episode)
            for name, actions in variants(twin.spec, oracle).items():
                ep, _ = run_pair(twin, actions)
                ep.sequence = name
                result.episodes.append(ep)
            bad = [e.sequence for e in result.episodes[first:] if not e.agrees]
            log(f"  T{TASK_NUMBERS[task]} scene {twin.index}: {'agree' if not bad else 'differ: ' + ', '.join(bad)}")
            built += 1
    except ConfigError as err:  # a scene midas cannot build: the task is skipped, and the table says why
        result.skipped = str(err)
    except Exception as err:  # a builder that breaks on a scene: say so in the table, go on with the next task
        result.skipped = f"scene {built}: {type(err).__name__}: {err}"
    return result


def print_table(results: list[TaskResult], scenes: int, level: str, minutes: float) -> None:
    took = f"; {minutes:.1f} min in all" if minutes == minutes else ""  # NaN: a table of saved runs
    print(f"Up to {scenes} scenes per task at {level} (seeds {EVAL_SEED_BASE} + i), 5 action sequences each where "
          f"the scene allows{took}.\n")  # fmt: skip
    print("| task | episodes | agree % | " + " | ".join(SEQUENCES) + " | final xy drift median / max (m) |")
    print("|---|---|---|" + "---|" * len(SEQUENCES) + "---|")
    for r in results:
        name = f"T{TASK_NUMBERS[r.task]} {r.task}"
        if r.skipped:
            print(f"| {name} | - | - |" + " - |" * len(SEQUENCES) + f" not compared: {r.skipped} |")
            continue
        n = len(r.episodes)
        agree = sum(e.agrees for e in r.episodes)
        cells = []
        for s in SEQUENCES:
            eps = [e for e in r.episodes if e.sequence == s]
            cells.append(f"{sum(e.agrees for e in eps)}/{len(eps)}" if eps else "-")
        drifts = [e.drift for e in r.episodes]
        print(f"| {name} | {n} | {100 * agree / n:.0f} | " + " | ".join(cells)
              + f" | {statistics.median(drifts):.3f} / {max(drifts):.3f} |")  # fmt: skip


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_tasks(ap, "all", "all, or a comma list of VIMA task names or T-numbers")
    ap.add_argument("--scenes", type=int, default=20, help="twin scenes (seeds) per task, each played 5 ways")
    add_level(ap)
    add_json(ap, "also write every episode's outcomes here")
    ap.add_argument("--from-json", nargs="+", default=None, help="print the table of saved runs; run nothing")
    return ap


def main() -> int:
    args = parser().parse_args()
    if args.from_json:
        print_table([r for path in args.from_json for r in load(path)], args.scenes, args.level, float("nan"))
        return 0
    tasks = twin_tasks("twins", args.tasks)
    if isinstance(tasks, int):
        return tasks
    from benchmarks.fidelity import chatter_to_stderr

    t0 = time.perf_counter()
    results = []
    with chatter_to_stderr():
        for task in tasks:
            results.append(run_task(task, args.level, args.scenes, lambda s: print(s, file=sys.stderr, flush=True)))
            if args.json:  # after every task, so an interrupted run keeps what it measured
                save(results, args.json)
    print_table(results, args.scenes, args.level, (time.perf_counter() - t0) / 60)
    return 0


def load(path: str) -> list[TaskResult]:
    with open(path) as f:
        return [TaskResult(r["task"], [Episode(**e) for e in r["episodes"]], r["skipped"]) for r in json.load(f)]


def save(results: list[TaskResult], path: str) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        json.dump([{"task": r.task, "skipped": r.skipped, "episodes": [e.__dict__ for e in r.episodes]}
                   for r in results], f, indent=1)  # fmt: skip
    os.replace(tmp, path)


if __name__ == "__main__":
    sys.exit(main())
