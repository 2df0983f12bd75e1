"""Running experiments: the one pipeline (data -> train -> evaluate) that every catalogued row and the demo go
through, each stage resuming what an earlier session left (data, finished training stages, the evaluation's
episode log) and timed per stage across sessions; and `experiment run`, which publishes a row's results to
`experiments/results/NAME/` (results.json/.md, committed) with the command and wall time in command.txt."""

from __future__ import annotations

import contextlib
import json
import shlex
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from midas.experiments.borrow import Borrowed, borrow, borrow_plan
from midas.experiments.catalog import ROOT, Experiment, executor_of, resolve, store_dir
from midas.experiments.plan import plan_text
from midas.train.stages import stage_done

if TYPE_CHECKING:
    from midas.train.stages import Stage

WALL_TIMES = "wall_times.json"
Heading = Callable[[str, Path], None]  # called as each stage starts: ("data" | "train" | "evaluate", its folder)


class StageClock:
    """Wall seconds per stage in `<run>/wall_times.json`, added to by every session: a full-suite run is killed
    and resumed several times and command.txt must still report its true total. A background thread charges
    each `tick` to the stage current at that moment (training runs its stages in one call, so a stage is known
    only from the trainer's outputs) and rewrites the small file, so a kill -9 loses at most one tick."""

    def __init__(self, path: Path, tick: float = 1.0) -> None:
        self.path, self.tick = path, tick
        self.data = json.loads(path.read_text()) if path.is_file() else {"sessions": 0, "seconds": {}}
        self.data["sessions"] += 1
        self._lock = threading.Lock()
        self._save()

    def _save(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps(self.data, indent=1) + "\n")
        tmp.replace(self.path)

    @contextlib.contextmanager
    def timing(self, stage: Callable[[], str]) -> Iterator[None]:
        last = time.monotonic()
        stop = threading.Event()

        def charge() -> None:
            nonlocal last
            with self._lock:
                now = time.monotonic()
                name = stage()
                self.data["seconds"][name] = round(self.data["seconds"].get(name, 0.0) + now - last, 2)
                last = now
                self._save()

        def loop() -> None:
            while not stop.wait(self.tick):
                charge()

        thread = threading.Thread(target=loop, daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()
            charge()

    def borrowed(self, lent: Borrowed) -> None:
        """Record stages taken over from another row with the minutes they took there, so command.txt says
        where a stage came from instead of counting it as free."""
        theirs = json.loads(p.read_text()) if (p := lent.donor / WALL_TIMES).is_file() else {"seconds": {}}
        with self._lock:
            for name in lent.stages:
                self.data.setdefault("borrowed", {})[name] = {
                    "from": lent.donor.name,
                    "seconds": theirs["seconds"].get(name),
                }
            self._save()

    def summary(self) -> str:
        seconds = self.data["seconds"]
        parts = ", ".join(f"{k} {v / 60:.1f}" for k, v in seconds.items())
        text = f"wall time {sum(seconds.values()) / 60:.1f} min in {self.data['sessions']} session(s): {parts} min"
        for name, b in self.data.get("borrowed", {}).items():
            there = f", {b['seconds'] / 60:.1f} min there" if b["seconds"] is not None else ""
            text += f"; {name} borrowed from {b['from']} (not counted{there})"
        return text


def _current_stage(run: Path, stages: list[Stage]) -> str:
    """The training stage running now: the first without a final checkpoint."""
    return next((s.name for s in stages if not stage_done(run, s.name)), stages[-1].name)


def run_stages(exp: Experiment, engine: tuple[str, str | None], clock: StageClock, heading: Heading) -> dict:
    """Generate (or reuse) the data, train (or reuse the finished stages), evaluate the final checkpoint into
    `exp.eval_dir` (resuming its episode log); returns the results document. Generation and evaluation run on
    `engine` (executor, Ray address: `executor_of`); training is torchrun's (docs/scaling.md)."""
    from midas.data.generate import generate
    from midas.evaluate.runner import evaluate
    from midas.train import train
    from midas.train.stages import plan_stages

    config, d, e = exp.config, exp.data, exp.scale.eval
    where = dict(zip(("executor", "ray_address"), engine))
    run = Path(config.out)
    stages = plan_stages(config)
    heading("data", Path(config.data.path))
    with clock.timing(lambda: "data"):
        report = generate(
            config.data.path,
            partition=d.partition,
            tasks=d.tasks,
            episodes_per_task=d.episodes_per_task,
            workers=d.workers,
            **where,
        )
    print(f"  {report}", flush=True)  # new and present episodes, and any shortfall: worth seeing before training
    heading("train", run)
    lent = borrow_plan(run, config)
    if lent is not None:
        borrow(run, lent)
        clock.borrowed(lent)
        print(f"  {', '.join(lent.stages)}: borrowed from {lent.donor} (made with this config)", flush=True)
    final = run / stages[-1].name / "final"
    if not stage_done(run, stages[-1].name):
        with clock.timing(lambda: _current_stage(run, stages)):
            final = Path(train(config, resume=True))
    heading("evaluate", exp.eval_dir)
    partition, tasks = exp.eval_target()
    with clock.timing(lambda: "evaluate"):
        return evaluate(
            str(final),
            partition=partition,
            tasks=tasks,
            episodes_per_task=e.episodes_per_task,
            workers=e.workers,
            out=exp.eval_dir,
            videos_per_task=e.videos_per_task,
            **where,
        )


def _publish(eval_dir: Path, out: Path) -> None:
    """Copy an evaluation's outputs (not its episode log) from the run folder to the committed results folder."""
    out.mkdir(parents=True, exist_ok=True)
    for name in ("results.json", "results.md", "results.csv"):
        shutil.copy2(eval_dir / name, out / name)
    for name in ("plots", "videos"):
        if (eval_dir / name).is_dir():
            shutil.copytree(eval_dir / name, out / name, dirs_exist_ok=True)


def run_experiment(name: str, root: Path = ROOT, executor: str | None = None, ray_address: str | None = None) -> Path:
    """`experiment run NAME`: print the row's plan, run its stages (`run_stages`, on `executor_of(scale,
    executor, ray_address)`), then publish its results and command.txt to `root/results/NAME/`."""
    exp = resolve(name, root)
    engine = executor_of(exp.scale, executor, ray_address)
    run = Path(exp.config.out)
    print(plan_text(name, root), flush=True)
    clock = StageClock(run / WALL_TIMES)

    def heading(stage: str, folder: Path) -> None:
        print(f"=== {name}: {stage} ({folder}) ===", flush=True)

    run_stages(exp, engine, clock, heading)
    out = root / "results" / name
    _publish(exp.eval_dir, out)
    row = exp.row
    where = f" (store {store_dir(row.scale, exp.scale, root)})" if exp.scale.store is not None else ""
    (out / "command.txt").write_text(
        f"midas experiment run {name}\n# scale: {root / row.scale}.yaml{where}, overrides: {shlex.join(row.overrides)}\n"
        + (f"# data: {json.dumps(row.data)}\n" if row.data else "")
        + f"# {clock.summary()}\n"
    )
    print(f"results: {out}")
    return out


def run_experiments(
    names: list[str], root: Path = ROOT, executor: str | None = None, ray_address: str | None = None
) -> list[Path]:
    """Several rows in order, never in parallel (two CPU jobs at once slow each several-fold). Every row's config
    is built first (`resolve`), so a misspelt last name or override fails now rather than an hour into the queue."""
    for name in names:
        executor_of(resolve(name, root).scale, executor)
    return [run_experiment(name, root, executor, ray_address) for name in names]
