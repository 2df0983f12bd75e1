"""Training checkpoints: policy weights + resolved config + full trainer state, no pickle anywhere.

A checkpoint directory holds
  config.json, model.safetensors   the policy (`Policy.save_pretrained`), loadable on its own for evaluation,
  checksums.json                   with the sha256 of those two that `Policy.from_pretrained` checks
  train_config.json                the resolved TrainConfig that produced it
  trainer_state.json               step, epoch, data position, best validation loss, scheduler and optimizer
                                   hyper-parameters, python/numpy RNG states
  trainer_state.safetensors        optimizer moments and torch (CPU/CUDA) RNG states

Together they let `--resume` continue a run killed with kill -9 so that its loss curve is identical to an
uninterrupted run's. Directories are written under a temporary name and renamed, so a kill or a full disk
mid-save leaves the previous checkpoint intact and never a half-written one.

trainer_state.json, written last, records the sha256 of every other file and of its own content, and every load
checks them: flipped bytes or a file cut short by a power loss (the rename can reach the disk before the data)
raise CheckpointError naming the file, and `--resume` falls back to the previous checkpoint. Checkpoints written
before checksums were recorded still load, with structural checks only (see `verify_checkpoint`)."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import random
import re
import shutil
from collections.abc import Collection, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from midas.errors import ConfigError, DamagedError
from midas.files import SHA256_KEY, SHA256_RECORD, check_sha256, sha256_file
from midas.policy.config import PolicyConfig
from midas.policy.model import POLICY_FILES, Policy
from midas.train.config import TrainConfig, saved_config_diff

STEP_RE = re.compile(r"^step_(\d{8})$")
FINAL, BEST = "final", "best"
STATE_JSON, STATE_TENSORS, CONFIG_JSON = SHA256_RECORD, "trainer_state.safetensors", "train_config.json"
REQUIRED = (*POLICY_FILES, CONFIG_JSON, STATE_JSON, STATE_TENSORS)
SHA256 = SHA256_KEY  # trainer_state.json key: {file name: hex digest}; its own entry covers the rest of the JSON


class CheckpointError(DamagedError, ValueError):
    """A checkpoint is missing files or damaged; the message names the file. Exit code 3 (midas.errors); a
    ValueError too for callers that already catch it. A checkpoint made with another config is a ConfigError
    (exit 2): the files are fine, the request is not."""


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
    meta = {
        "python": [version, list(state), gauss],
        "numpy": [np_state[0], np_state[1].tolist(), int(np_state[2]), int(np_state[3]), float(np_state[4])],
    }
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


def save_checkpoint(
    path: Path,
    policy: Policy,
    config: TrainConfig,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    progress: Progress,
) -> Path:
    """Write atomically (temp dir + rename), trainer_state.json last with the checksums. A failed save (a full
    disk) removes its temp dir, so the space comes back and no half-written folder stays behind. A frozen
    prompt LM is not stored: it reloads from its package."""
    tmp = path.with_name(path.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        with writing(tmp):
            policy.save_pretrained(tmp, include_prompt_lm=policy.config.lm_freeze != "frozen")
            config.save(tmp / CONFIG_JSON)
            opt_meta, opt_tensors = _optimizer_state(optimizer)
            rng_meta, rng_tensors = _rng_state()
            save_file({**opt_tensors, **rng_tensors}, tmp / STATE_TENSORS)
            sched = {k: v for k, v in scheduler.state_dict().items() if k != "lr_lambdas"}
            sums = {f.relative_to(tmp).as_posix(): sha256_file(f) for f in sorted(tmp.rglob("*")) if f.is_file()}
            state = {
                "progress": asdict(progress),
                "optimizer": opt_meta,
                "scheduler": sched,
                "rng": rng_meta,
                SHA256: sums,
            }
            sums[STATE_JSON] = _state_digest(state)
            (tmp / STATE_JSON).write_text(json.dumps(state, indent=1) + "\n")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _replace(tmp, path)
    return path


@contextlib.contextmanager
def writing(path: Path) -> Iterator[None]:
    """Name `path` in an OS error raised while writing it. Python's write errors carry no file name, and
    safetensors reports one as a SafetensorError with the errno only in its text, so a full disk would show as a
    bare "No space left on device" or a traceback instead of midas.errors' one line naming the file."""
    try:
        yield
    except SafetensorError as err:
        found = re.search(r"\(os error (\d+)\)", str(err))
        if found is None:
            raise
        code = int(found.group(1))
        raise OSError(code, os.strerror(code), str(path)) from err
    except OSError as err:
        if err.filename is not None or err.errno is None:
            raise
        raise OSError(err.errno, err.strerror, str(path)) from err


def _state_digest(state: dict[str, Any]) -> str:
    """The sha256 of trainer_state.json's content without its own entry, over a canonical dump, so that the
    file's indentation does not matter and the digest can live inside the file it covers."""
    body = {**state, SHA256: {k: v for k, v in state[SHA256].items() if k != STATE_JSON}}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _replace(tmp: Path, dst: Path) -> None:
    """Move the finished folder `tmp` to `dst`. An existing `dst` is renamed aside first and removed after, so
    the moment without a `dst` lasts two renames rather than a whole rmtree."""
    old = dst.with_name(dst.name + ".old")
    if old.exists():
        shutil.rmtree(old)
    if dst.exists():
        dst.rename(old)
    tmp.rename(dst)
    shutil.rmtree(old, ignore_errors=True)


def verify_checkpoint(path: Path) -> dict[str, Any]:
    """Check a training checkpoint before trusting it and return its trainer state; CheckpointError names the
    missing or damaged file. Every file is compared with the sha256 recorded when it was saved. A checkpoint
    written before checksums were recorded (no "sha256" in trainer_state.json) still loads: its JSON files must
    parse and its safetensors headers fit their files, which catches truncation but not flipped bytes."""
    for name in REQUIRED:
        if not (path / name).is_file():
            raise CheckpointError(f"checkpoint {path} is incomplete: {name} missing")
    state = _read_json(path, STATE_JSON)
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {path} is damaged: {STATE_JSON} is not a mapping")
    sums = state.get(SHA256)
    if sums is None:
        for name in REQUIRED:
            if name.endswith(".json"):
                _read_json(path, name)
            else:
                _read_header(path, name)
    else:
        if not isinstance(sums, dict) or _state_digest(state) != sums.get(STATE_JSON):
            raise CheckpointError(f"checkpoint {path} is damaged: {STATE_JSON} does not match its sha256")
        check_sha256(path, sums, [name for name in sums if name != STATE_JSON], error=CheckpointError)
    missing = [k for k in ("progress", "optimizer", "scheduler", "rng") if k not in state]
    if missing:
        raise CheckpointError(f"checkpoint {path} is damaged: {STATE_JSON} lacks {missing}")
    try:
        Progress(**state["progress"])
    except TypeError as err:
        raise CheckpointError(f"checkpoint {path} is damaged: {STATE_JSON} progress ({err})") from err
    return state


def _read_json(path: Path, name: str) -> Any:
    try:
        return json.loads((path / name).read_text())
    except FileNotFoundError as err:
        raise CheckpointError(f"checkpoint {path} is incomplete: {name} missing") from err
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"checkpoint {path} is damaged: {name} is not valid JSON ({err})") from err


def _read_header(path: Path, name: str) -> None:
    try:
        with safe_open(path / name, "pt"):
            pass
    except SafetensorError as err:
        raise CheckpointError(f"checkpoint {path} is damaged: {name} ({err})") from err


def check_config(path: Path, config: TrainConfig, ignore: Collection[str] = ()) -> None:
    """Refuse to resume from a checkpoint made with another config, naming every differing field; the fields
    in RESUME_MAY_CHANGE (logging, loader processes, the folder) and `ignore` (those the checkpoint's stage never
    reads: `stages.unread_fields`) may differ."""
    diff = saved_config_diff(_read_json(path, CONFIG_JSON), config, ignore)
    if diff:
        raise ConfigError(
            f"checkpoint {path} was made with a different config; differing fields:\n  "
            + "\n  ".join(diff)
            + "\n(use another `out` directory, or the original config)"
        )


def load_checkpoint(
    path: Path,
    policy: Policy,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
) -> Progress:
    """Verify, then restore weights, optimizer, scheduler and the RNG states into existing objects."""
    state = verify_checkpoint(path)
    policy.load_weights(load_file(path / "model.safetensors"), allow_missing_lm=True)
    tensors = load_file(path / STATE_TENSORS)
    _load_optimizer_state(optimizer, state["optimizer"], tensors)
    scheduler.load_state_dict({**scheduler.state_dict(), **state["scheduler"]})
    _set_rng_state(state["rng"], tensors)
    return Progress(**state["progress"])


def load_policy(path: Path, config: PolicyConfig | None = None) -> Policy:
    """`Policy.from_pretrained` for a checkpoint a run starts from: a training checkpoint is verified whole
    first (its trainer state too, so a damaged previous stage is named as one), and `from_pretrained` names a
    damaged policy-only folder (a released checkpoint has no trainer state)."""
    if (path / STATE_JSON).is_file():
        verify_checkpoint(path)
    return Policy.from_pretrained(path, config=config)


def read_progress(path: Path) -> Progress:
    return Progress(**json.loads((path / STATE_JSON).read_text())["progress"])


def checkpoints(stage_dir: Path) -> list[Path]:
    """A stage's checkpoint folders, newest first (`final`, then the step folders by step), unchecked. Temp
    folders of an interrupted save never match."""
    steps = sorted((p for p in stage_dir.glob("step_*") if STEP_RE.match(p.name) and p.is_dir()), reverse=True)
    return [p for p in [stage_dir / FINAL] if p.is_dir()] + steps


def resume_point(stage_dir: Path) -> tuple[Path | None, list[CheckpointError]]:
    """The newest checkpoint of a stage that verifies, and the errors of the newer ones skipped as damaged, so
    one bad save costs the steps since the previous checkpoint, not the run. (None, []) for a stage not begun;
    CheckpointError naming the folder when every checkpoint in it is damaged."""
    damaged = []
    for path in checkpoints(stage_dir):
        try:
            verify_checkpoint(path)
        except CheckpointError as err:
            damaged.append(err)
            continue
        return path, damaged
    if damaged:
        raise CheckpointError(
            f"no usable checkpoint in {stage_dir}: "
            + "; ".join(map(str, damaged))
            + f"; move {stage_dir} away to train this stage again from its start"
        )
    return None, []


def prune(stage_dir: Path, keep_last: int) -> None:
    """Keep the newest `keep_last` step checkpoints (`best` and `final` are separate directories)."""
    steps = sorted(p for p in stage_dir.glob("step_*") if STEP_RE.match(p.name))
    for p in steps[: max(len(steps) - keep_last, 0)]:
        shutil.rmtree(p)


def copy_as(src: Path, dst: Path) -> None:
    """Replace `dst` by a copy of `src` (used for `best`), atomically; file by file so that a full disk names
    the file (shutil.copytree gathers errors into one without an errno)."""
    tmp = dst.with_name(dst.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        tmp.mkdir()
        for f in sorted(p for p in src.rglob("*") if p.is_file()):
            target = tmp / f.relative_to(src)
            target.parent.mkdir(parents=True, exist_ok=True)
            with writing(target):
                shutil.copy2(f, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _replace(tmp, dst)
