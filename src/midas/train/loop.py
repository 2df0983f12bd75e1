"""The step-based trainer: stages pretrain (-> pretrain2) -> finetune, each with its own schedule and checkpoints.

Determinism is designed in, because `--resume` after kill -9 must reproduce the uninterrupted loss curve:
* data order is a function of (seed, stage, epoch) only (midas.train.batching), and a resume skips
  the micro-batches already consumed in the current epoch;
* per-sample randomness (Modified FT, augmentation) uses a Generator seeded by (seed, stage, epoch, index);
* the DataLoader gets its own Generator so creating an iterator never advances the global torch RNG, whose
  state (dropout) is saved in every checkpoint with the python and numpy ones.

Output layout: <out>/<stage>/{step_XXXXXXXX, best, final}/, <out>/metrics.jsonl, <out>/tb/<stage>/, and
<out>/.lock while a run writes there."""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from midas.data.format import DatasetError
from midas.data.manifest import read_manifest
from midas.data.reader import TrajectoryDataset
from midas.data.sample import Sample
from midas.data.validate import validate_dataset
from midas.errors import ConfigError, EnvironmentFault
from midas.files import FolderLock
from midas.policy.actions import ActionTokenizer
from midas.policy.collate import Batch, collate
from midas.policy.model import Policy
from midas.policy.prompt_tokenizer import PromptTokenizer
from midas.train import checkpoint as ckpt
from midas.train import distributed
from midas.train.batching import epoch_batches
from midas.train.config import TrainConfig
from midas.train.objectives import SampleTransform
from midas.train.precision import autocast, describe, resolve_precision

KILL_ENV = "MIDAS_TRAIN_KILL_AFTER_STEP"  # test hook: SIGKILL self after this global step (crash injection)
LOCK_NAME = ".lock"
STAGE_IDS = {"pretrain": 1, "pretrain2": 2, "finetune": 3}


@dataclass(frozen=True)
class Stage:
    name: str
    steps: int
    attention: str  # "causal" | "masked"
    transform: SampleTransform
    init: str | None = None  # "previous" (whole policy), "object_encoder" (two-step), a path, or None (fresh)


class StopRequest:
    """SIGTERM (a scheduler's pre-emption) or SIGINT (Ctrl-C) while training: the step under way finishes, a
    checkpoint is saved and named, and the process exits with 128 + the signal number, so `--resume` continues
    from that step instead of the last periodic checkpoint (or from nothing). A second Ctrl-C stops at once.
    Handlers are installed only in the main thread (Python allows no other) and restored afterwards."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signum = signum

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def plan_stages(config: TrainConfig) -> list[Stage]:
    """The stages this config runs, in order."""
    stages: list[Stage] = []
    p = config.pretrain
    if p.enabled:
        t = SampleTransform(
            rewrite_inverse_dynamics=p.objective != "imitation",
            modified_ft_prob=p.modified_ft_prob,
            augment=p.augment,
            color_jitter=p.color_jitter,
            grayscale_prob=p.grayscale_prob,
            bbox_shift_px=p.bbox_shift_px,
        )
        attn = "masked" if p.objective == "masked" else "causal"
        stages.append(Stage("pretrain", p.steps, attn, t))
        if p.two_step:
            stages.append(Stage("pretrain2", p.two_step_steps, attn, t, init="object_encoder"))
    f = config.finetune
    if f.enabled:
        init = "previous" if stages else f.init
        stages.append(Stage("finetune", f.steps, "causal", SampleTransform(False, f.modified_ft_prob), init=init))
    return stages  # never empty: TrainConfig.validate refuses a config with both stages off


class StageDataset(Dataset):
    """A trajectory dataset seen through one stage's transform; randomness keyed by (seed, stage, epoch, index)."""

    def __init__(self, base: Dataset, transform: SampleTransform, seed: int, stage_id: int, train: bool) -> None:
        self.base, self.transform, self.seed, self.stage_id, self.train = base, transform, seed, stage_id, train
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.base)  # type: ignore[arg-type]

    @functools.cached_property
    def tasks(self) -> list[str]:
        """The task of every index: what task-grouped batching groups by, read once rather than every epoch."""
        return [self.base.record(i).task for i in range(len(self))]  # type: ignore[attr-defined]

    def __getitem__(self, index: int) -> Sample:
        rng = np.random.default_rng([self.seed, self.stage_id, self.epoch, index])
        return self.transform(self.base[index], rng, self.train)


class Collator:
    """Picklable collate_fn for DataLoader workers."""

    def __init__(self, config: TrainConfig) -> None:
        self.actions = ActionTokenizer(action_dims=config.policy.action_dims)
        self.prompts = PromptTokenizer.from_config(config.policy)
        self.max_prompt_tokens = config.policy.max_prompt_tokens

    def __call__(self, samples: Sequence[Sample]) -> Batch:
        return collate(samples, self.actions, self.prompts, self.max_prompt_tokens)


def lr_lambda(steps: int, warmup_fraction: float, lr: float, min_lr: float):
    """Linear warm-up over `warmup_fraction * steps`, then cosine from `lr` to `min_lr` at the last step."""
    warmup = max(1, round(warmup_fraction * steps))
    floor = min_lr / lr

    def f(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        progress = min(1.0, (step - warmup) / max(1, steps - warmup))
        return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))

    return f


def _canonical_task(name: str) -> str:
    """The benchmark's name for a task alias or T-number; a name it does not know (an imported dataset's
    own task) stays as it is."""
    from midas.bench.tasks import resolve_task

    try:
        return resolve_task(name)
    except ValueError:
        return name


def check_dataset(config: TrainConfig) -> list[str]:
    """Validate the dataset before the first step and resolve the task list (tasks minus exclude_tasks). With
    `data.validate_checksums` (the default) every shard's sha256 is compared with the manifest, so damage that
    no cheaper check sees stops the run before it trains on it."""
    root = config.data.path
    if not os.path.isdir(root):
        raise DatasetError(f"dataset folder {root} does not exist (generate one with `midas data generate`)")
    errors = [str(p) for p in validate_dataset(root, checksums=config.data.validate_checksums) if p.severity == "error"]
    if errors:
        raise DatasetError(f"dataset {root} is not usable:\n  " + "\n  ".join(errors[:20]))
    counts = read_manifest(root).counts
    # Names are compared canonically (T9 = twist), so an alias in the config, or in a dataset written before
    # generation canonicalised its names, cannot let an excluded task leak into training.
    stored: dict[str, list[str]] = {}
    for t in sorted(counts):
        stored.setdefault(_canonical_task(t), []).append(t)
    wanted = [_canonical_task(t) for t in config.data.tasks] if config.data.tasks is not None else list(stored)
    unknown = sorted(set(wanted) - set(stored))
    if unknown:
        raise ConfigError(f"data.tasks {unknown} not in dataset {root} (has {sorted(counts)})")
    excluded = {_canonical_task(t) for t in config.data.exclude_tasks}
    tasks = [name for t in dict.fromkeys(wanted) if t not in excluded for name in stored[t]]
    if not tasks:
        raise ConfigError(f"no tasks left after data.exclude_tasks={config.data.exclude_tasks}")
    return tasks


def _autocast(config: TrainConfig, device: torch.device) -> contextlib.AbstractContextManager:
    """The autocast context of `config.precision` on `device`, for callers outside a Trainer (benchmarks)."""
    return autocast(resolve_precision(config.precision, device), device)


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


class Trainer:
    """Runs the planned stages; `policy` is the last stage's model (unwrapped) after `run()`."""

    def __init__(self, config: TrainConfig, resume: bool = False) -> None:
        self.config, self.resume = config, resume
        self.out = Path(config.out)
        self.dist = distributed.setup(config.device)
        self.policy: Policy | None = None
        self.stop = StopRequest()
        if self.dist.device.type == "cpu":
            torch.set_num_threads(max(1, config.threads))
        # Resolved once: `auto` times a matmul on first use, and the choice must not change within a run.
        self.precision = resolve_precision(config.precision, self.dist.device)

    # ------------------------------------------------------------------------------------------- setup

    def _loaders_base(self, tasks: list[str]) -> tuple[TrajectoryDataset, TrajectoryDataset]:
        d = self.config.data
        train = TrajectoryDataset(d.path, tasks, "train", val_fraction=d.val_fraction, split_seed=0)
        val = TrajectoryDataset(d.path, tasks, "val", val_fraction=d.val_fraction, split_seed=0)
        if d.max_trajectories is not None:
            train.entries = train.entries[: d.max_trajectories]
        return train, val

    def _micro_batch(self) -> int:
        o = self.config.optim
        per = o.batch_size // (o.grad_accum * self.dist.world_size)
        if per < 1 or per * o.grad_accum * self.dist.world_size != o.batch_size:
            raise ConfigError(
                f"optim.batch_size={o.batch_size} does not split into grad_accum={o.grad_accum} x "
                f"world_size={self.dist.world_size} equal micro-batches"
            )
        return per

    def _batches(self, ds: StageDataset, seed: int, epoch: int, skip: int, micro: int) -> list[list[int]]:
        batches = epoch_batches(
            ds.tasks, micro, self.dist.world_size, self.dist.rank, seed, epoch, self.config.data.batch_grouping
        )
        if not batches:
            raise ConfigError(
                f"{len(ds)} training trajectories cannot fill one micro-batch of {micro} per rank "
                f"({self.dist.world_size} ranks); lower optim.batch_size"
            )
        return batches[skip:]

    def _loader(self, ds: Dataset, batches: list[list[int]], collator: Collator) -> DataLoader:
        w = self.config.data.workers
        return DataLoader(
            ds,
            batch_sampler=batches,
            collate_fn=collator,
            num_workers=w,
            generator=torch.Generator(),
            persistent_workers=False,
            pin_memory=self.dist.device.type == "cuda",
            prefetch_factor=4 if w > 0 else None,
        )

    def _build_policy(self, stage: Stage, previous: Path | None, stage_index: int) -> Policy:
        torch.manual_seed(self.config.seed + 1000 * stage_index)
        if stage.init in (None, "object_encoder"):
            policy = Policy(self.config.policy)
            if stage.init == "object_encoder":
                assert previous is not None
                prev = ckpt.load_policy(previous)
                policy.object_encoder.load_state_dict(prev.object_encoder.state_dict())
            return policy
        path = previous if stage.init == "previous" else Path(stage.init)
        assert path is not None  # "previous" is planned only after another stage
        return ckpt.load_policy(path, config=self.config.policy)

    # --------------------------------------------------------------------------------------------- run

    def run(self) -> Path:
        config, out = self.config, self.out
        config.validate()
        tasks = check_dataset(config)
        stages = plan_stages(config)
        with contextlib.ExitStack() as held:
            if self.dist.is_main:  # two runs writing one folder would interleave their checkpoints and metrics
                held.enter_context(
                    FolderLock(
                        out / LOCK_NAME, "another training run", "wait for it to finish, or choose another `out`"
                    )
                )
            starts = self._resume_points(stages)
            if self.dist.is_main:
                with ckpt.writing(out / "train_config.json"):
                    config.save(out / "train_config.json")
            distributed.barrier(self.dist)
            logger = Logger(config, out, self.dist.is_main)
            held.callback(distributed.teardown, self.dist)
            held.callback(logger.close)
            o = config.optim
            if self.dist.is_main:
                print(
                    f"midas train: {len(tasks)} tasks, effective batch {o.batch_size} = {self._micro_batch()} "
                    f"per micro-batch x {o.grad_accum} accumulation x {self.dist.world_size} ranks, "
                    f"device {self.dist.device}, {describe(config.precision, self.precision, self.dist.device)}",
                    file=sys.stderr,
                )
            held.enter_context(self.stop)
            previous: Path | None = None
            for i, stage in enumerate(stages):
                try:
                    previous = self._run_stage(
                        stage, i, previous, starts.get(stage.name), tasks, logger, [s.name for s in stages[:i]]
                    )
                except torch.cuda.OutOfMemoryError as err:
                    raise EnvironmentFault(
                        f"out of GPU memory in {stage.name} with micro-batches of "
                        f"{self._micro_batch()}: raise optim.grad_accum (the same recipe in "
                        "smaller micro-batches) or lower optim.batch_size"
                    ) from err
        assert previous is not None
        return previous

    def _resume_points(self, stages: list[Stage]) -> dict[str, Path]:
        """Each stage's checkpoint to continue from. Without --resume, existing checkpoints are refused rather
        than overwritten; with it, a damaged newest checkpoint is reported and the one before it used, and a
        checkpoint made with another config is refused."""
        if not self.resume:
            existing = [p for s in stages for p in ckpt.checkpoints(self.out / s.name)]
            if existing:
                raise ConfigError(
                    f"{self.out} already holds checkpoints ({existing[0]}); pass --resume to continue "
                    "that run or choose another `out`"
                )
            return {}
        points = {}
        for s in stages:
            path, damaged = ckpt.resume_point(self.out / s.name)
            if path is None:
                continue
            for err in damaged if self.dist.is_main else []:
                print(f"midas train: {err}; resuming from {path.name}", file=sys.stderr)
            ckpt.check_config(path, self.config)
            points[s.name] = path
        if not points and self.dist.is_main:
            print(
                f"midas train: --resume: no checkpoint in {self.out} yet, starting from the beginning", file=sys.stderr
            )
        return points

    def _run_stage(
        self,
        stage: Stage,
        index: int,
        previous: Path | None,
        resume_from: Path | None,
        tasks: list[str],
        logger: Logger,
        earlier: list[str],
    ) -> Path:
        config, dist = self.config, self.dist
        stage_dir = self.out / stage.name
        if resume_from is not None and ckpt.read_progress(resume_from).done:
            if dist.is_main:
                print(f"midas train: stage {stage.name} already finished ({resume_from})", file=sys.stderr)
            return resume_from

        policy = self._build_policy(stage, previous, index).to(dist.device)
        params = [p for p in policy.parameters() if p.requires_grad]
        opt = torch.optim.AdamW(
            params, lr=config.optim.lr, betas=config.optim.betas, weight_decay=config.optim.weight_decay
        )
        sched = torch.optim.lr_scheduler.LambdaLR(
            opt, lr_lambda(stage.steps, config.optim.warmup_fraction, config.optim.lr, config.optim.min_lr)
        )
        progress = ckpt.Progress(stage.name)
        if resume_from is not None:
            progress = ckpt.load_checkpoint(resume_from, policy, opt, sched)
            if dist.is_main:
                print(f"midas train: resuming {stage.name} at step {progress.step} from {resume_from}", file=sys.stderr)
        logger.truncate(set(earlier), stage.name, progress.step)
        model: torch.nn.Module = policy
        if dist.enabled:
            # find_unused_parameters: the masked objective skips the prompt encoder, causal skips mask_token.
            model = DistributedDataParallel(
                policy,
                device_ids=[dist.device.index] if dist.device.type == "cuda" else None,
                find_unused_parameters=True,
            )

        base_train, base_val = self._loaders_base(tasks)
        sid = STAGE_IDS[stage.name]
        train_ds = StageDataset(base_train, stage.transform, config.seed, sid, train=True)
        val_ds = StageDataset(base_val, stage.transform, config.seed, sid, train=False)
        collator = Collator(config)
        micro = self._micro_batch()
        accum = config.optim.grad_accum
        samples_per_step = micro * accum * dist.world_size
        kill_at = int(os.environ.get(KILL_ENV, "-1"))

        def batches_from(epoch: int, skip: int) -> Iterator[Batch]:
            train_ds.epoch = epoch
            return iter(
                self._loader(train_ds, self._batches(train_ds, config.seed + sid, epoch, skip, micro), collator)
            )

        it = batches_from(progress.epoch, progress.batch_in_epoch)
        bar = tqdm(
            total=stage.steps,
            initial=progress.step,
            desc=stage.name,
            disable=not (dist.is_main and config.log.progress),
            dynamic_ncols=True,
        )
        model.train()
        wait_s, t_log, n_log = 0.0, time.perf_counter(), 0
        while progress.step < stage.steps:
            total = torch.zeros((), device=dist.device)
            for micro_i in range(accum):
                t0 = time.perf_counter()
                try:
                    batch = next(it)
                except StopIteration:
                    progress.epoch, progress.batch_in_epoch = progress.epoch + 1, 0
                    it = batches_from(progress.epoch, 0)
                    batch = next(it)
                batch = batch.to(dist.device)
                wait_s += time.perf_counter() - t0
                progress.batch_in_epoch += 1
                sync = micro_i == accum - 1 or not dist.enabled
                with contextlib.nullcontext() if sync else model.no_sync(), autocast(self.precision, dist.device):
                    loss = model(batch, attention=stage.attention).loss / accum
                loss.backward()
                total += loss.detach()
            grad_norm = torch.nn.utils.clip_grad_norm_(params, config.optim.grad_clip)
            lr = sched.get_last_lr()[0]
            opt.step()
            sched.step()
            opt.zero_grad(set_to_none=True)
            progress.step += 1
            n_log += 1
            bar.update(1)
            step = progress.step
            if step % config.log.log_every == 0 or step == stage.steps:
                mean_loss = float(distributed.all_reduce_mean(total, dist))
                dt = time.perf_counter() - t_log
                rate = n_log * samples_per_step / dt if dt > 0 else 0.0
                logger.log(
                    stage.name,
                    step,
                    {
                        "loss": mean_loss,
                        "lr": lr,
                        "grad_norm": float(grad_norm),
                        "samples_per_s": rate,
                        "data_wait_frac": wait_s / dt if dt else 0.0,
                    },
                )
                bar.set_postfix(loss=f"{mean_loss:.4f}", lr=f"{lr:.2e}", sps=f"{rate:.1f}")
                wait_s, t_log, n_log = 0.0, time.perf_counter(), 0
            last = step == stage.steps
            if step % config.log.eval_every == 0 or last:
                val = self._validate(policy, val_ds, collator, stage)
                if val is not None:
                    logger.log(stage.name, step, {"val_loss": val})
                    if dist.is_main:
                        bar.write(f"{stage.name} step {step}: val_loss {val:.4f}")
                    improved = progress.best_val_loss is None or val < progress.best_val_loss
                    progress.best_val_loss = val if improved else progress.best_val_loss
                else:
                    improved = False
                model.train()
            else:
                improved = False
            if step % config.log.checkpoint_every == 0 or last:
                progress.done = last
                if dist.is_main:
                    path = ckpt.save_checkpoint(
                        stage_dir / ckpt.FINAL if last else ckpt.step_dir(stage_dir, step),
                        policy,
                        config,
                        opt,
                        sched,
                        progress,
                    )
                    if improved:
                        ckpt.copy_as(path, stage_dir / ckpt.BEST)
                    ckpt.prune(stage_dir, config.log.keep_last)
                distributed.barrier(dist)
            elif improved and dist.is_main:
                ckpt.copy_as(
                    ckpt.save_checkpoint(ckpt.step_dir(stage_dir, step), policy, config, opt, sched, progress),
                    stage_dir / ckpt.BEST,
                )
                ckpt.prune(stage_dir, config.log.keep_last)
            if step == kill_at:
                os.kill(os.getpid(), signal.SIGKILL)
            if self.stop.signum is not None:
                saved = step % config.log.checkpoint_every == 0 or last or improved
                path = stage_dir / ckpt.FINAL if last else ckpt.step_dir(stage_dir, step)
                if dist.is_main and not saved:
                    ckpt.save_checkpoint(path, policy, config, opt, sched, progress)
                    ckpt.prune(stage_dir, config.log.keep_last)
                distributed.barrier(dist)
                if dist.is_main:
                    bar.close()
                    print(
                        f"midas train: {signal.Signals(self.stop.signum).name}: saved checkpoint {path} at {stage.name} "
                        f"step {step}/{stage.steps}; continue with --resume",
                        file=sys.stderr,
                        flush=True,
                    )
                raise SystemExit(128 + self.stop.signum)
        bar.close()
        self.policy = policy
        return stage_dir / ckpt.FINAL

    @torch.no_grad()
    def _validate(self, model: torch.nn.Module, ds: StageDataset, collator: Collator, stage: Stage) -> float | None:
        """Mean loss over the first `val_batches` batches of the held-out trajectories (fixed order, no
        augmentation), averaged over ranks; None when the split is empty."""
        if len(ds) == 0:
            return None
        micro = self._micro_batch()
        order = list(range(len(ds)))[self.dist.rank :: self.dist.world_size]
        batches = [order[k : k + micro] for k in range(0, len(order), micro)][: self.config.log.val_batches]
        model.eval()
        total = torch.zeros((), device=self.dist.device)
        n = 0
        for batch in self._loader(ds, batches, collator):
            with autocast(self.precision, self.dist.device):
                total += model(batch.to(self.dist.device), attention=stage.attention).loss.float()
            n += 1
        return float(distributed.all_reduce_mean(total / max(n, 1), self.dist))


def train(config: TrainConfig, *, resume: bool = False) -> Path:
    """Run every enabled stage of `config`; returns the final checkpoint directory of the last stage."""
    return Trainer(config, resume=resume).run()
