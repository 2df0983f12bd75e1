"""What an evaluation run covers: the result groups (table columns), their tasks, and one work item per episode.

A group is a column of the results table. The four generalisation levels are groups of their own; the paper's
extra suites become groups too: `icl` (T9, T10, T11 with edited prompts), `new` (T18-T21) and `text-L1..L3`
(pure-text prompts for T1, T3, T16, T17). Task lists come from the benchmark (`LEVEL_TASKS`), never from a copy
here, and a task the backend does not provide (VIMA-Bench has no T18-T21) becomes a "not implemented" cell instead
of an error, so every backend produces a full-shaped table."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

LEVELS = ("L1", "L2", "L3", "L4")
SUITES = ("all", "icl", "new", "text")

# The paper's ICL suite is "a new L4 suite": T9 and T11 are held out of training, so all three are unseen tasks and
# run with the code-default (L4) object and texture sets, like VIMA-Bench's novel-task level.
ICL_TASKS = ("twist", "follow_motion", "follow_order")
ICL_LEVEL = "L4"
NEW_TASKS = ("move_then_rotate", "rotate_then_move", "move_then_stack", "stack_then_move")
NEW_LEVEL = "L4"
TEXT_TASKS = ("visual_manipulation", "rotate", "manipulate_old_neighbor", "pick_in_order_then_restore")
TEXT_LEVELS = ("L1", "L2", "L3")

PromptTransform = Callable[[str, str, dict], tuple[str, dict]]


@dataclass(frozen=True)
class Cell:
    """One (group, task) cell of the results table, planned before any episode runs."""

    group: str
    level: str
    task: str
    task_number: int
    prompt_mode: str  # "original", "icl" or "pure_text"
    status: str  # "ok" or "not implemented"
    reason: str = ""


@dataclass(frozen=True)
class EvalItem:
    """One episode to run. `level` picks the env's task arguments; `group` is the table column it counts toward."""

    group: str
    level: str
    task: str
    task_number: int
    index: int
    seed: int
    prompt_mode: str
    record_video: bool

    @property
    def env_key(self) -> tuple[str, str, str]:
        return self.group, self.task, self.level

    @property
    def key(self) -> tuple[str, str, int]:
        """What names an episode in the episode log (`EpisodeRecord.key` is the same triple)."""
        return self.group, self.task, self.index


def _task_numbers() -> dict[str, int]:
    from midas.bench.tasks import TASK_NUMBERS

    return dict(TASK_NUMBERS)


def implemented_tasks() -> set[str]:
    from midas.bench.tasks import TASKS

    return set(TASKS)


def resolve_task_name(name: str) -> str:
    """Canonical task name for a name, alias or T-number, including tasks the benchmark has not implemented yet."""
    numbers = _task_numbers()
    key = name.strip().split("/")[-1]
    digits = key[1:] if key[:1] in "Tt" else key
    if digits.isdigit():
        by_number = {n: t for t, n in numbers.items()}
        if int(digits) in by_number:
            return by_number[int(digits)]
    if key in numbers:
        return key
    from midas.bench.tasks import resolve_task

    try:
        return resolve_task(key)
    except ValueError:
        valid = ", ".join(f"T{n} {t}" for t, n in sorted(numbers.items(), key=lambda kv: kv[1]))
        raise ValueError(f"unknown task {name!r}; valid tasks: {valid}") from None


def parse_tasks(spec: str | list[str] | None) -> list[str] | None:
    """`None`/"all" means every task of the partition; otherwise a comma list (or list) of names or T-numbers."""
    if spec is None or (isinstance(spec, str) and spec.strip().lower() == "all"):
        return None
    parts = spec.split(",") if isinstance(spec, str) else list(spec)
    names = [resolve_task_name(p) for p in parts if p.strip()]
    if not names:
        raise ValueError("--tasks is empty; give 'all' or a list such as T1,T3")
    return names


def _level_name(name: str) -> str:
    from midas.bench.partitions import LONG_NAMES

    key = LONG_NAMES.get(name, name)
    key = key.upper() if key.lower() in {"l1", "l2", "l3", "l4"} else key
    if key not in LEVELS:
        valid = ", ".join(list(LEVELS) + list(SUITES) + list(LONG_NAMES))
        raise ValueError(f"unknown partition {name!r}; valid partitions: {valid}")
    return key


def prompt_transform(mode: str) -> PromptTransform:
    """The prompt transform for a mode: the benchmark's own edits (midas.bench.prompts) for icl and pure_text."""
    if mode == "original":
        return lambda task, prompt, assets: (prompt, assets)
    from midas.bench import prompts

    fn = {"icl": prompts.edit_for_icl, "pure_text": prompts.to_pure_text}[mode]
    return lambda task, prompt, assets: _as_prompt_pair(fn(task, prompt, assets), assets)


def _as_prompt_pair(out: str | tuple[str, dict], assets: dict) -> tuple[str, dict]:
    """A transform may return the new prompt alone or (prompt, assets); a prompt alone keeps the assets it names."""
    if isinstance(out, tuple):
        return out[0], out[1]
    return out, {k: v for k, v in assets.items() if "{" + k + "}" in out}


def _group_specs(partition: str, pure_text: bool) -> list[tuple[str, str, tuple[str, ...], str]]:
    """(group, level, tasks, prompt mode) for each group a partition or suite covers. A comma list ("icl,new")
    covers each of its parts, in order, as one run: the in-context rows are measured on both suites at once."""
    parts = [p.strip() for p in partition.split(",")]
    if len(parts) > 1:
        specs = [spec for part in parts for spec in _group_specs(part, pure_text)]
        groups = [group for group, *_ in specs]
        if len(set(groups)) < len(groups):
            raise ValueError(f"partition {partition!r} names a group twice ({', '.join(groups)})")
        return specs
    from midas.bench.partitions import LEVEL_TASKS

    base_mode = "pure_text" if pure_text else "original"
    key = partition.strip()
    if key.lower() == "all":
        return [(lvl, lvl, tuple(LEVEL_TASKS[lvl]), base_mode) for lvl in LEVELS]
    if key.lower() == "icl":
        return [("icl", ICL_LEVEL, ICL_TASKS, "icl")]
    if key.lower() == "new":
        return [("new", NEW_LEVEL, NEW_TASKS, base_mode)]
    if key.lower() == "text":
        return [(f"text-{lvl}", lvl, TEXT_TASKS, "pure_text") for lvl in TEXT_LEVELS]
    lvl = _level_name(key)
    return [(lvl, lvl, tuple(LEVEL_TASKS[lvl]), base_mode)]


def plan(
    partition: str,
    tasks: str | list[str] | None,
    episodes_per_task: int,
    seed_base: int,
    videos_per_task: int,
    pure_text: bool = False,
    available: set[str] | None = None,
) -> tuple[list[Cell], list[EvalItem]]:
    """The table cells and the episodes of a run. Seeds are `seed_base + i` for episode i of every cell, so two runs
    with the same settings face the same scenes. `available` is the backend's task set (default: midas.bench's)."""
    if episodes_per_task < 1:
        raise ValueError(f"episodes per task must be >= 1, got {episodes_per_task}")
    wanted = parse_tasks(tasks)
    numbers = _task_numbers()
    available = implemented_tasks() if available is None else available
    cells: list[Cell] = []
    items: list[EvalItem] = []
    specs = _group_specs(partition, pure_text)
    covered = {t for _, _, group_tasks, _ in specs for t in group_tasks}
    if wanted is not None:
        missing = [t for t in wanted if t not in covered]
        if missing:
            listed = ", ".join(f"T{numbers[t]}" for t in sorted(covered, key=numbers.__getitem__))
            bad = ", ".join(f"T{numbers[t]} {t}" for t in missing)
            raise ValueError(f"{bad} not evaluated in partition {partition!r} (its tasks: {listed})")
    for group, level, group_tasks, mode in specs:
        for task in sorted(group_tasks, key=numbers.__getitem__):
            if wanted is not None and task not in wanted:
                continue
            if task not in available:
                cells.append(
                    Cell(
                        group,
                        level,
                        task,
                        numbers[task],
                        mode,
                        "not implemented",
                        f"task {task} is not implemented by the backend yet",
                    )
                )
                continue
            cells.append(Cell(group, level, task, numbers[task], mode, "ok"))
            for i in range(episodes_per_task):
                items.append(EvalItem(group, level, task, numbers[task], i, seed_base + i, mode, i < videos_per_task))
    return cells, items
