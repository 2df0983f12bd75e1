"""A training run's metrics: metrics.jsonl always (plots without TensorBoard), TensorBoard by default, W&B when
asked; after a resume the records the run is about to redo are dropped, so the log reads as one uninterrupted run."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from midas.train import checkpoint as ckpt
from midas.train.config import TrainConfig


class Logger:
    """metrics.jsonl always (plots without TensorBoard); TensorBoard by default; W&B when asked. Rank 0 only."""

    def __init__(self, config: TrainConfig, out: Path, active: bool) -> None:
        self.active = active
        self.path = out / "metrics.jsonl"
        self.tb: dict[str, Any] = {}
        self.config = config
        self.wandb = None
        if active and config.log.wandb:
            try:
                import wandb
            except ImportError:
                print(
                    "midas train: log.wandb=true but wandb is not installed (pip install wandb); "
                    "logging to TensorBoard and metrics.jsonl only",
                    file=sys.stderr,
                )
            else:
                self.wandb = wandb.init(
                    project=config.log.wandb_project, mode=config.log.wandb_mode, dir=str(out), config=config.to_dict()
                )

    def truncate(self, keep: set[str], stage: str, step: int) -> None:
        """After a resume: drop records written after the checkpoint (the run is about to redo them), and lines
        that are not records: the torn last line of a run stopped by a full disk or a power loss, with a warning
        naming them. Rewritten through a temp file, so a failure here cannot cut the log short."""
        if not self.active or not self.path.exists():
            return
        kept, torn = [], []
        for number, line in enumerate(self.path.read_text(errors="replace").splitlines(), 1):
            record = _record(line)
            if record is None:
                torn += [number] if line.strip() else []
            elif record["stage"] in keep or (record["stage"] == stage and record["step"] <= step):
                kept.append(line)
        if torn:
            print(
                f"midas train: {self.path}: dropped line(s) {', '.join(map(str, torn))}, not a complete record "
                "(a write cut short)",
                file=sys.stderr,
            )
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            with ckpt.writing(tmp):
                tmp.write_text("".join(ln + "\n" for ln in kept))
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        tmp.replace(self.path)

    def log(self, stage: str, step: int, values: dict[str, float]) -> None:
        if not self.active:
            return
        with ckpt.writing(self.path), self.path.open("a") as f:
            f.write(json.dumps({"stage": stage, "step": step, **values}) + "\n")
        if self.config.log.tensorboard:
            if stage not in self.tb:
                from torch.utils.tensorboard import SummaryWriter

                self.tb[stage] = SummaryWriter(str(self.path.parent / "tb" / stage))
            for k, v in values.items():
                self.tb[stage].add_scalar(k, v, step)
        if self.wandb is not None:
            self.wandb.log({f"{stage}/{k}": v for k, v in values.items()}, step=None)

    def close(self) -> None:
        for w in self.tb.values():
            w.close()
        if self.wandb is not None:
            self.wandb.finish()


def _record(line: str) -> dict[str, Any] | None:
    """A metrics.jsonl line as its record, or None for one that is not a whole record."""
    try:
        record = json.loads(line)
    except json.JSONDecodeError:
        return None
    ok = isinstance(record, dict) and isinstance(record.get("stage"), str) and isinstance(record.get("step"), int)
    return record if ok else None
