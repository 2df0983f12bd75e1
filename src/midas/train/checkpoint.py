"""Training checkpoints: policy weights + resolved config + full trainer state, no pickle anywhere.

A checkpoint directory holds
  config.json, model.safetensors   the policy (`Policy.save_pretrained`), loadable on its own for evaluation
  train_config.json                the resolved TrainConfig that produced it
  trainer_state.json               step, epoch, data position, best validation loss, scheduler and optimizer
                                   hyper-parameters, python/numpy RNG states
  trainer_state.safetensors        optimizer moments and torch (CPU/CUDA) RNG states

Together they let `--resume` continue a run killed with kill -9 so that its loss curve is identical to an
uninterrupted run's. Directories are written under a temporary name and renamed, so a kill mid-save leaves the
previous checkpoint intact and never a half-written one."""

from __future__ import annotations

import json
import random
import re
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from midas.errors import DamagedError
from midas.policy.model import Policy
from midas.train.config import TrainConfig, config_diff

STEP_RE = re.compile(r"^step_(\d{8})$")
FINAL, BEST = "final", "best"
STATE_JSON, STATE_TENSORS, CONFIG_JSON = "trainer_state.json", "trainer_state.safetensors", "train_config.json"


class CheckpointError(DamagedError, ValueError):
    """A checkpoint cannot be used for the requested run (other config, missing or damaged files); the message
    says why. Exit code 3 (midas.errors); a ValueError too for callers that already catch it."""


@dataclass
class Progress:
    """Where a stage is: optimizer steps done, and the data position (epoch, micro-batches into it)."""

    stage: str
    step: int = 0
    epoch: int = 0
    batch_in_epoch: int = 0
    best_val_loss: float | None = None
    done: bool = False


def step_dir(stage_dir: Path, step: int) -> Path:
    return stage_dir / f"step_{step:08d}"


def _rng_state() -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    version, state, gauss = random.getstate()
    np_state = np.random.get_state()
    meta = {"python": [version, list(state), gauss],
            "numpy": [np_state[0], np_state[1].tolist(), int(np_state[2]), int(np_state[3]), float(np_state[4])]}
    tensors = {"rng.torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        for i, s in enumerate(torch.cuda.get_rng_state_all()):
            tensors[f"rng.cuda.{i}"] = s
    return meta, tensors


def _set_rng_state(meta: dict[str, Any], tensors: dict[str, torch.Tensor]) -> None:
    version, state, gauss = meta["python"]
    random.setstate((version, tuple(state), gauss))
    name, keys, pos, has_gauss, cached = meta["numpy"]
    np.random.set_state((name, np.asarray(keys, np.uint32), pos, has_gauss, cached))
    torch.set_rng_state(tensors["rng.torch"])
    cuda = [tensors[k] for k in sorted(tensors) if k.startswith("rng.cuda.")]
    if cuda and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(cuda[: torch.cuda.device_count()])


def _optimizer_state(opt: torch.optim.Optimizer) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for idx, st in sd["state"].items():
        for k, v in st.items():
            if isinstance(v, torch.Tensor):
                tensors[f"opt.{idx}.{k}"] = v.detach().cpu().contiguous().reshape(v.shape)
            else:
                scalars[f"{idx}.{k}"] = v
    return {"param_groups": sd["param_groups"], "scalars": scalars}, tensors


def _load_optimizer_state(opt: torch.optim.Optimizer, meta: dict[str, Any], tensors: dict[str, torch.Tensor]) -> None:
    state: dict[int, dict[str, Any]] = {}
    for key, v in tensors.items():
        if key.startswith("opt."):
            _, idx, name = key.split(".", 2)
            state.setdefault(int(idx), {})[name] = v
    for key, v in meta["scalars"].items():
        idx, name = key.split(".", 1)
        state.setdefault(int(idx), {})[name] = v
    groups = [{**g, "betas": tuple(g["betas"])} if "betas" in g else g for g in meta["param_groups"]]
    opt.load_state_dict({"state": state, "param_groups": groups})


def save_checkpoint(path: Path, policy: Policy, config: TrainConfig, optimizer: torch.optim.Optimizer,
                    scheduler: torch.optim.lr_scheduler.LRScheduler, progress: Progress) -> Path:
    """Write atomically (temp dir + rename). A frozen prompt LM is not stored: it reloads from its package."""
    tmp = path.with_name(path.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    policy.save_pretrained(tmp, include_prompt_lm=policy.config.lm_freeze != "frozen")
    config.save(tmp / CONFIG_JSON)
    opt_meta, opt_tensors = _optimizer_state(optimizer)
    rng_meta, rng_tensors = _rng_state()
    sched = {k: v for k, v in scheduler.state_dict().items() if k != "lr_lambdas"}
    state = {"progress": asdict(progress), "optimizer": opt_meta, "scheduler": sched, "rng": rng_meta}
    (tmp / STATE_JSON).write_text(json.dumps(state, indent=1) + "\n")
    save_file({**opt_tensors, **rng_tensors}, tmp / STATE_TENSORS)
    if path.exists():
        shutil.rmtree(path)
    tmp.rename(path)
    return path


def check_config(path: Path, config: TrainConfig) -> None:
    """Refuse to resume from a checkpoint made with another config, naming every differing field."""
    saved_file = path / CONFIG_JSON
    if not saved_file.is_file():
        raise CheckpointError(f"{path} is not a training checkpoint (no {CONFIG_JSON})")
    saved = json.loads(saved_file.read_text())
    diff = config_diff(saved, config.to_dict())
    if diff:
        raise CheckpointError(f"checkpoint {path} was made with a different config; differing fields:\n  "
                              + "\n  ".join(diff) + "\n(use another `out` directory, or the original config)")


def load_checkpoint(path: Path, policy: Policy, optimizer: torch.optim.Optimizer,
                    scheduler: torch.optim.lr_scheduler.LRScheduler, restore_rng: bool = True) -> Progress:
    """Restore weights, optimizer, scheduler and (optionally) RNG states into existing objects."""
    for name in ("model.safetensors", STATE_JSON, STATE_TENSORS):
        if not (path / name).is_file():
            raise CheckpointError(f"checkpoint {path} is incomplete: {name} missing")
    weights = load_file(path / "model.safetensors")
    policy.load_weights(weights, allow_missing_lm=True)
    state = json.loads((path / STATE_JSON).read_text())
    tensors = load_file(path / STATE_TENSORS)
    _load_optimizer_state(optimizer, state["optimizer"], tensors)
    scheduler.load_state_dict({**scheduler.state_dict(), **state["scheduler"]})
    if restore_rng:
        _set_rng_state(state["rng"], tensors)
    return Progress(**state["progress"])


def read_progress(path: Path) -> Progress:
    return Progress(**json.loads((path / STATE_JSON).read_text())["progress"])


def latest_checkpoint(stage_dir: Path) -> Path | None:
    """The final checkpoint if the stage finished, else the highest-step complete one."""
    final = stage_dir / FINAL
    if (final / STATE_TENSORS).is_file():
        return final
    steps = sorted(p for p in stage_dir.glob("step_*") if STEP_RE.match(p.name) and (p / STATE_TENSORS).is_file())
    return steps[-1] if steps else None


def prune(stage_dir: Path, keep_last: int) -> None:
    """Keep the newest `keep_last` step checkpoints (`best` and `final` are separate directories)."""
    steps = sorted(p for p in stage_dir.glob("step_*") if STEP_RE.match(p.name))
    for p in steps[: max(len(steps) - keep_last, 0)]:
        shutil.rmtree(p)


def copy_as(src: Path, dst: Path) -> None:
    """Replace `dst` by a copy of `src` (used for `best`), atomically."""
    tmp = dst.with_name(dst.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    shutil.copytree(src, tmp)
    if dst.exists():
        shutil.rmtree(dst)
    tmp.rename(dst)
