"""Stage rates of the experiment pipeline (data -> pretrain -> fine-tune -> evaluate) and the wall time they project
for a recipe. One place for the arithmetic, so `benchmarks/pipeline_speed.py` (which measures the rates at a small
fraction of a recipe's scale) and `midas experiment plan` (which estimates a row before it runs) give the same
figure from the same rates.

A projection is rates x amounts plus each stage's fixed start-up, nothing more: generation at the measured
episodes/s of its worker count (linear in workers when a recipe asks for another count, an assumption that holds
only up to the machine's cores), training at the measured steps/s of each stage for the measured policy and batch
(scaled by the batch ratio when the recipe's differs, rough), the first pass over the data at the measured read
cost per trajectory (the sample cache is empty then), and evaluation at the measured episodes/s. Numpy-free and
torch-free: the plan verb imports it without loading either."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

RATES_FILE = "stage_rates.json"  # in an experiments folder, written by `benchmarks/pipeline_speed.py --save`
STAGES = ("data", "pretrain", "finetune", "evaluate")


@dataclass(frozen=True)
class Recipe:
    """What a run does, in the units the rates count: episodes to generate, optimizer steps per training stage,
    episodes to evaluate."""

    episodes: int
    gen_workers: int
    stage_steps: dict[str, int]  # training stage name -> steps (midas.train.stages.plan_stages order)
    batch_size: int
    policy: str
    trajectories: int  # what training reads once before its sample cache holds them (0: already cached)
    eval_episodes: int
    eval_workers: int


def recipe_for(
    config: Any, *, episodes: int, gen_workers: int, eval_episodes: int, eval_workers: int, policy: str,
    done_stages: Any = (), dataset_episodes: int | None = None,
) -> Recipe:  # fmt: skip
    """The Recipe of a training config (`midas.train.TrainConfig`: its stages' steps, batch, validation share) with
    `episodes` still to generate and `eval_episodes` to evaluate; stages named in `done_stages` count 0 steps, and
    training reads `dataset_episodes` (default `episodes`: a run from nothing) once when any stage is left. What
    `experiment plan` and the pipeline benchmark both build, so they count a row alike."""
    from midas.train.stages import plan_stages

    steps = {s.name: 0 if s.name in done_stages else int(s.steps) for s in plan_stages(config)}
    dataset = int(episodes if dataset_episodes is None else dataset_episodes)
    return Recipe(
        episodes=max(0, int(episodes)),
        gen_workers=int(gen_workers),
        stage_steps=steps,
        batch_size=int(config.optim.batch_size),
        policy=str(policy),
        trajectories=round(dataset * (1 - float(config.data.val_fraction))) if any(steps.values()) else 0,
        eval_episodes=int(eval_episodes),
        eval_workers=int(eval_workers),
    )


@dataclass
class StageRates:
    """Measured rates (`benchmarks/pipeline_speed.py`); `note` says on what and how (machine, load, commit)."""

    gen_workers: int
    gen_episodes_per_s: float  # all workers together, start-up excluded
    gen_startup_s: float  # spawning workers, building their envs, the first episodes' cold caches
    policy: str
    batch_size: int
    steps_per_s: dict[str, float]  # per training stage, start-up and first-step warm-up excluded
    read_s_per_trajectory: float  # a sample read from the shards (no cache yet), in the training process
    train_startup_s: float  # building the policy and datasets, validation and checkpoints of a short run
    eval_workers: int
    eval_episodes_per_s: float
    eval_startup_s: float
    eval_policy: str = ""
    measured: str = ""  # ISO date
    note: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> StageRates:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


def save_rates(path: str | Path, rates: StageRates) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(rates.to_json(), indent=1) + "\n")
    tmp.replace(path)


def load_rates(path: str | Path) -> StageRates | None:
    """The rates saved at `path`, or None when there are none (or they cannot be read: an estimate is optional)."""
    try:
        return StageRates.from_json(json.loads(Path(path).read_text()))
    except (OSError, ValueError, TypeError):
        return None


@dataclass
class Projection:
    seconds: dict[str, float]  # per stage of STAGES (training stages under their own names)
    assumptions: list[str]

    @property
    def total(self) -> float:
        return sum(self.seconds.values())

    def summary(self) -> str:
        parts = ", ".join(f"{k} {v / 60:.1f}" for k, v in self.seconds.items())
        return f"~{self.total / 60:.0f} min ({parts} min)"


def project(recipe: Recipe, rates: StageRates) -> Projection:
    """Wall seconds per stage of `recipe` at `rates`. Stages with nothing to do cost nothing (no start-up either):
    pass the amounts still to do (episodes not yet on disk, stages not finished) to estimate a resumed run."""
    notes: list[str] = []
    out: dict[str, float] = {}
    out["data"] = _episodes_seconds(
        "generation", recipe.episodes, recipe.gen_workers, rates.gen_workers, rates.gen_episodes_per_s,
        rates.gen_startup_s, notes,
    )  # fmt: skip
    batch_ratio = recipe.batch_size / rates.batch_size
    if batch_ratio != 1:
        notes.append(f"training steps/s scaled by batch {rates.batch_size} -> {recipe.batch_size}")
    if recipe.policy != rates.policy:
        notes.append(f"training rates were measured on policy {rates.policy}, not {recipe.policy}")
    first = True
    for name, steps in recipe.stage_steps.items():
        if steps <= 0:
            continue
        rate = rates.steps_per_s.get(name) or _mean(rates.steps_per_s.values())
        if name not in rates.steps_per_s:
            notes.append(f"no measured rate for stage {name}: the mean of the measured stages")
        seconds = steps / (rate / batch_ratio)
        if first:  # start-up and the uncached first pass over the data happen once per training run
            seconds += rates.train_startup_s + recipe.trajectories * rates.read_s_per_trajectory
            first = False
        out[name] = seconds
    out["evaluate"] = _episodes_seconds(
        "evaluation", recipe.eval_episodes, recipe.eval_workers, rates.eval_workers, rates.eval_episodes_per_s,
        rates.eval_startup_s, notes,
    )  # fmt: skip
    return Projection(out, notes)


def _episodes_seconds(
    what: str, episodes: int, workers: int, measured_workers: int, rate: float, startup: float, notes: list[str]
) -> float:
    """An episode stage (generation, evaluation): start-up plus episodes at the measured rate, scaled linearly when
    the recipe's worker count is not the measured one; nothing to do costs nothing."""
    if episodes <= 0:
        return 0.0
    if workers != measured_workers:
        rate *= workers / measured_workers
        notes.append(f"{what} scaled from {measured_workers} to {workers} workers (linear)")
    return startup + episodes / rate


def _mean(values: Any) -> float:
    vals = [float(v) for v in values if v]
    return sum(vals) / len(vals) if vals else math.nan
