"""The typed reader of results.json: what `compare`, the experiment reports and a release read of a finished
evaluation, as dataclasses rather than string subscripts, so a field this code reads and the file lacks is one
line naming the file and the dotted key when the file is read, not a KeyError in the middle of a table.

The document itself is made (and written, as results.json/.md/.csv) by `results.build_results`; `Results.document`
keeps it whole for the tables that format the same shape an evaluation returns in memory (`results.level_table`).
Keys this reader does not name are left in the document: a results file holds more than any reader needs."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from midas.errors import ConfigError
from midas.evaluate.results import load_results


@dataclass(frozen=True)
class TaskResult:
    """A row of `tasks`: one (group, task) cell. `success_pct` and `ci95_pct` are None where no episode ran to an
    outcome (a task not implemented, or every episode lost)."""

    group: str
    task: str
    task_number: int
    status: str
    episodes: int
    successes: int
    success_pct: float | None
    ci95_pct: list[float] | None
    lost: int = 0


@dataclass(frozen=True)
class GroupResult:
    """A row of `groups`: a level or suite; its score is the mean of its tasks' rates."""

    group: str
    mean_success_pct: float | None
    tasks_evaluated: int
    tasks_planned: int
    episodes: int


@dataclass(frozen=True)
class RunSettings:
    """What `settings` records of the run that the readers compare or print (evaluate/settings.py writes it)."""

    policy: str
    backend: str
    partition: str
    episodes_per_task: int
    seed_base: int
    pure_text: bool
    step_cap: str
    segmentation: str
    scene_version: int | None = None
    rules_version: int | None = None
    allow_training_seeds: bool = False
    policy_fingerprint: str | None = None
    git_commit: str | None = None


@dataclass(frozen=True)
class Results:
    """A results.json, read and checked (`read_results`)."""

    path: Path
    settings: RunSettings
    groups: list[GroupResult]
    tasks: list[TaskResult]
    document: dict[str, Any]


def read_results(path: str | Path) -> Results:
    """results.json from a run folder (or the file itself), checked for the schema and the fields read here."""
    p = Path(path)
    p = p / "results.json" if p.is_dir() else p
    data = load_results(p)  # the one reader of the file and its schema
    return Results(
        p,
        _typed(RunSettings, data.get("settings"), p, "settings"),
        [_typed(GroupResult, g, p, f"groups[{i}]") for i, g in enumerate(data.get("groups", []))],
        [_typed(TaskResult, c, p, f"tasks[{i}]") for i, c in enumerate(data.get("tasks", []))],
        data,
    )


def _typed(cls: type, raw: Any, path: Path, where: str) -> Any:
    """`cls` from one mapping of the file by the one config builder (`build_config`), given the keys `cls` names
    (the file holds more); a missing or mistyped one is refused with its dotted key and the file."""
    from midas.train.config import build_config

    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: {where} is not a mapping")
    names = {f.name for f in dataclasses.fields(cls)}
    try:
        return build_config(cls, {k: v for k, v in raw.items() if k in names}, f"{where}.")
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None
