"""Finished training stages that one row can take over from another row of the same store.

Rows that differ only in fine-tuning (the in-context suite's MIDAS, w/o Modified FT and pretrain-only rows; a
fine-tuning lever beside the release) would otherwise pretrain the same policy again: the same data, seed and
pretraining config give the same weights (a pretraining stage reads none of the fields `UNREAD_FIELDS` names),
so the second pretraining costs 20-40 CPU minutes per row and adds nothing but noise to the comparison. Before a
row trains, `borrow_plan` looks through its store's other run folders for the longest run of leading stages whose
final checkpoints were made with this row's config on every field those stages read, and `borrow` hard-links
them into this row's folder (with their metrics records), where the trainer finds them finished. Only a row with
no checkpoint of its own borrows, so a stage is never mixed from two runs. Torch-free: `experiment plan` shows
what a run would borrow."""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from midas.train.config import TrainConfig, saved_config_diff
from midas.train.stages import UNREAD_FIELDS, plan_stages, stage_done

CONFIG_JSON = "train_config.json"  # what every checkpoint folder holds (midas.train.checkpoint.CONFIG_JSON)
METRICS = "metrics.jsonl"


@dataclass(frozen=True)
class Borrowed:
    donor: Path  # the run folder the stages come from
    stages: tuple[str, ...]  # leading stages, in plan order


def _owns_checkpoints(run: Path, config: TrainConfig) -> bool:
    return any((run / s.name).is_dir() and any((run / s.name).iterdir()) for s in plan_stages(config))


def _reusable_prefix(donor: Path, config: TrainConfig) -> tuple[str, ...]:
    """The leading stages of `config` that `donor` finished with a config equal on every field they read."""
    names: list[str] = []
    for stage in plan_stages(config):
        saved = donor / stage.name / "final" / CONFIG_JSON
        if not stage_done(donor, stage.name) or not saved.is_file():
            break
        try:
            if saved_config_diff(json.loads(saved.read_text()), config, UNREAD_FIELDS[stage.name]):
                break
        except (OSError, ValueError):
            break  # unreadable: not a donor (the trainer reports damaged checkpoints of its own run)
        names.append(stage.name)
    return tuple(names)


def borrow_plan(run: Path, config: TrainConfig) -> Borrowed | None:
    """The sibling run (in `run`'s parent folder) with the longest reusable run of leading stages, first by name
    among equals; None when `run` already holds a checkpoint or no sibling has a stage to give."""
    if _owns_checkpoints(run, config) or not run.parent.is_dir():
        return None
    best: Borrowed | None = None
    for donor in sorted(p for p in run.parent.iterdir() if p.is_dir() and p.name != run.name):
        names = _reusable_prefix(donor, config)
        if names and (best is None or len(names) > len(best.stages)):
            best = Borrowed(donor, names)
    return best


def _link_tree(src: Path, dst: Path) -> None:
    """Hard links where the file system allows (checkpoint files are written once, never changed), else copies,
    into a temp folder renamed at the end: a kill -9 midway leaves no half checkpoint the trainer would read."""
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)

    def link(a: str, b: str) -> None:
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)

    shutil.copytree(src, tmp, copy_function=link)
    tmp.replace(dst)


def borrow(run: Path, plan: Borrowed) -> None:
    """Take `plan`'s stages over: each stage's final checkpoint, then the donor's metrics records of those stages
    (so curves and reports read the row whole). The trainer then finds them finished and starts after them."""
    for name in plan.stages:
        (run / name).mkdir(parents=True, exist_ok=True)
        _link_tree(plan.donor / name / "final", run / name / "final")
    source = plan.donor / METRICS
    if source.is_file():
        lines = [ln for ln in source.read_text(errors="replace").splitlines() if _stage_of(ln) in plan.stages]
        tmp = run / (METRICS + ".tmp")
        tmp.write_text("".join(ln + "\n" for ln in lines))
        tmp.replace(run / METRICS)


def _stage_of(line: str) -> str | None:
    try:
        return json.loads(line).get("stage")
    except (ValueError, AttributeError):
        return None
