"""The step-based trainer: stages pretrain (-> pretrain2) -> finetune, each with its own schedule and checkpoints.

Determinism is designed in, because `--resume` after kill -9 must reproduce the uninterrupted loss curve:
* data order is a function of (seed, stage, epoch) only (midas.train.batching), and a resume skips
  the micro-batches already consumed in the current epoch;
* per-sample randomness (Modified FT, augmentation) uses a Generator seeded by (seed, stage, epoch, index);
* the DataLoader gets its own Generator so creating an iterator never advances the global torch RNG, whose
  state (dropout) is saved in every checkpoint with the python and numpy ones.

Output layout: <out>/<stage>/{step_XXXXXXXX, best, final}/, <out>/metrics.jsonl, <out>/tb/<stage>/, and
<out>/.lock while a run writes there.

One idea at a little over 500 lines: the loop and the state a resume must restore (its plan, data, metrics and
schedule live in midas.train.stages / dataset / metrics)."""

from __future__ import annotations

import contextlib
import math
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from midas.data.reader import TrajectoryDataset
from midas.errors import ConfigError, DivergedError, EnvironmentFault
from midas.files import LOCK_NAME, FolderLock
from midas.policy.collate import Batch
from midas.policy.model import Policy
from midas.train import checkpoint as ckpt
from midas.train import distributed, memory
from midas.train.batching import epoch_batches
from midas.train.config import TrainConfig
from midas.train.dataset import Collator, StageDataset, check_dataset
from midas.train.metrics import Logger
from midas.train.precision import autocast, describe, resolve_precision
from midas.train.stages import STAGE_IDS, UNREAD_FIELDS, Stage, lr_lambda, plan_stages
from midas.train.turn_stage import train_turn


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


@dataclass
class StepResult:
    """What one optimizer step reports to its logging: the summed micro-batch loss (this rank), the gradient norm
    before clipping, the learning rate the step used, and the matching loss and accuracy (None when off)."""

    loss: torch.Tensor
    grad_norm: float
    lr: float
    match: torch.Tensor | None = None  # (2,) mean match_loss and match_accuracy over the micro-batches that had one
    turn: torch.Tensor | None = None  # (2,) mean turn_loss and turn_accuracy, the same way


@dataclass
class StageRun:
    """A stage under way: the state its named steps (`Trainer._open_stage`, `_train_step`, `_after_step`) share,
    and the throughput counters since the last metrics record."""

    stage: Stage
    dir: Path
    policy: Policy
    model: torch.nn.Module  # `policy`, or the DDP wrapper around it
    params: list[torch.nn.Parameter]
    opt: torch.optim.Optimizer
    sched: torch.optim.lr_scheduler.LambdaLR
    progress: ckpt.Progress
    train_ds: StageDataset
    val_ds: StageDataset
    collator: Collator
    bar: tqdm
    batches: Iterator[Batch] = field(default_factory=lambda: iter(()))  # set by Trainer._open_stage
    wait_s: float = 0.0
    t_log: float = field(default_factory=time.perf_counter)
    n_log: int = 0
    saved: Path | None = None  # the stage's newest checkpoint on disk, named when training diverges


class Trainer:
    """Runs the planned stages; `policy` is the last stage's model (unwrapped) after `run()`."""

    def __init__(self, config: TrainConfig, resume: bool = False) -> None:
        self.config, self.resume = config, resume
        self.out = Path(config.out)
        self.dist = distributed.setup(config.device)
        self.policy: Policy | None = None
        self.stop = StopRequest()
        self._data: tuple[TrajectoryDataset, TrajectoryDataset] | None = None  # (train, val), shared by the stages
        if self.dist.device.type == "cpu":
            torch.set_num_threads(max(1, config.threads))
        # Resolved once: `auto` times a matmul on first use, and the choice must not change within a run.
        self.precision = resolve_precision(config.precision, self.dist.device)

    # ------------------------------------------------------------------------------------------- setup

    def _loaders_base(self, tasks: list[str]) -> tuple[TrajectoryDataset, TrajectoryDataset]:
        d = self.config.data
        cache = int(d.cache_gb * 2**30)
        slots = self.config.policy.match_weight > 0  # the matching loss's targets, read only when it trains
        turns = self.config.policy.turn_weight > 0  # the turn loss's targets, likewise
        split = dict(val_fraction=d.val_fraction, split_seed=0, scene_slots=slots, turns=turns)
        train = TrajectoryDataset(d.path, tasks, "train", cache_bytes=cache, **split)
        val = TrajectoryDataset(d.path, tasks, "val", **split)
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
                    f"device {self.dist.device}, {describe(config.precision, self.precision, self.dist.device)}, "
                    f"allocator {memory.allocator_in_use()}",
                    file=sys.stderr,
                )
            held.enter_context(self.stop)
            previous: Path | None = None
            for i, stage in enumerate(stages):
                start = starts.get(stage.name)
                if start is not None and ckpt.read_progress(start).done:
                    if self.dist.is_main:
                        print(f"midas train: stage {stage.name} already finished ({start})", file=sys.stderr)
                    previous = start
                    continue
                run_stage = self._run_turn_stage if stage.name == "turn" else self._run_stage
                try:
                    previous = run_stage(stage, i, previous, start, tasks, logger, [s.name for s in stages[:i]])
                except torch.cuda.OutOfMemoryError as err:
                    raise EnvironmentFault(
                        f"out of GPU memory in {stage.name} with micro-batches of "
                        f"{self._micro_batch()}: raise optim.grad_accum (the same recipe in "
                        "smaller micro-batches) or lower optim.batch_size"
                    ) from err
                except RuntimeError as err:
                    if not is_loader_death(err):
                        raise
                    raise EnvironmentFault(
                        f"{str(err).splitlines()[0].rstrip('. ')} in {stage.name} (out of memory? killed by hand?); "
                        "the last checkpoint is kept: rerun with --resume (data.workers=0 reads in this process)"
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
            ckpt.check_config(path, self.config, UNREAD_FIELDS[s.name])
            points[s.name] = path
        if not points and self.dist.is_main:
            what = "no checkpoint" if (self.out / "train_config.json").is_file() else "no run (nothing to resume)"
            print(f"midas train: --resume: {what} in {self.out} yet, starting from the beginning", file=sys.stderr)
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
        """Open the stage, take optimizer steps until it is done, each followed by its logging, validation and
        checkpointing, and return its final checkpoint."""
        run = self._open_stage(stage, index, previous, resume_from, tasks)
        logger.truncate(set(earlier), stage.name, run.progress.step)
        run.model.train()
        while run.progress.step < stage.steps:
            self._after_step(run, self._train_step(run), logger)
        run.bar.close()
        self.policy = run.policy
        return run.dir / ckpt.FINAL

    def _run_turn_stage(
        self,
        stage: Stage,
        index: int,
        previous: Path | None,
        resume_from: Path | None,
        tasks: list[str],
        logger: Logger,
        earlier: list[str],
    ) -> Path:
        """The turn stage (`midas.train.turn_stage`): the previous stage's policy with its turn modules trained
        alone on the twist trajectories of the training split; only its final checkpoint is saved, so an
        interrupted turn stage starts again (`resume_from`, never a finished one here, is not used)."""
        if "twist" not in tasks:
            raise ConfigError("turn.steps > 0 but the training data has no twist trajectories to learn the turn from")
        config, t, d = self.config, self.config.turn, self.config.data
        policy = self._build_policy(stage, previous, index).to(self.dist.device)
        twist = TrajectoryDataset(d.path, ["twist"], "train", val_fraction=d.val_fraction, split_seed=0, turns=True)
        bar = tqdm(total=stage.steps, desc=stage.name, disable=not (self.dist.is_main and config.log.progress))
        logger.truncate(set(earlier), stage.name, 0)

        def on_step(step: int, loss: float, accuracy: float) -> None:
            bar.update(1)
            if step % config.log.log_every == 0 or step == stage.steps:
                logger.log(stage.name, step, {"turn_loss": loss, "turn_accuracy": accuracy, "lr": t.lr})
            if self.stop.signum is not None:  # nothing of the stage is kept: a resume starts it again
                bar.close()
                print(
                    f"midas train: {signal.Signals(self.stop.signum).name} at {stage.name} step {step}/{stage.steps}; "
                    "the turn stage saves no step checkpoints, --resume starts it again",
                    file=sys.stderr,
                    flush=True,
                )
                raise SystemExit(128 + self.stop.signum)

        opt = train_turn(policy, twist, stage.steps, t.batch_size, t.lr, config.seed + STAGE_IDS[stage.name], on_step)
        bar.close()
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda _: 1.0)
        path = self.out / stage.name / ckpt.FINAL
        if self.dist.is_main:
            progress = ckpt.Progress(stage.name, step=stage.steps, done=True)
            ckpt.save_checkpoint(path, policy, config, opt, sched, progress)
        distributed.barrier(self.dist)
        return path

    def _open_stage(
        self, stage: Stage, index: int, previous: Path | None, resume_from: Path | None, tasks: list[str]
    ) -> StageRun:
        """The stage's model, optimizer and schedule, restored from `resume_from` when given, and its data from
        the position the checkpoint recorded."""
        config, dist = self.config, self.dist
        policy = self._build_policy(stage, previous, index).to(dist.device)
        params = [p for p in policy.parameters() if p.requires_grad]
        o = config.optim
        opt = torch.optim.AdamW(params, lr=o.lr, betas=o.betas, weight_decay=o.weight_decay)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_lambda(stage.steps, o.warmup_fraction, o.lr, o.min_lr))
        progress = ckpt.Progress(stage.name)
        if resume_from is not None:
            progress = ckpt.load_checkpoint(resume_from, policy, opt, sched)
            if dist.is_main:
                print(f"midas train: resuming {stage.name} at step {progress.step} from {resume_from}", file=sys.stderr)
        model: torch.nn.Module = policy
        if dist.enabled:
            # find_unused_parameters: the masked objective skips the prompt encoder, causal skips mask_token.
            model = DistributedDataParallel(
                policy,
                device_ids=[dist.device.index] if dist.device.type == "cuda" else None,
                find_unused_parameters=True,
            )
        if self._data is None:
            # One pair for every stage: the stages read the same trajectories, so a second sample cache would hold
            # the same samples twice (and fine-tuning's first epoch would read from disk what pretraining cached).
            self._data = self._loaders_base(tasks)
        base_train, base_val = self._data
        sid = STAGE_IDS[stage.name]
        bar = tqdm(
            total=stage.steps,
            initial=progress.step,
            desc=stage.name,
            disable=not (dist.is_main and config.log.progress),
            dynamic_ncols=True,
        )
        run = StageRun(
            stage=stage,
            dir=self.out / stage.name,
            policy=policy,
            model=model,
            params=params,
            opt=opt,
            sched=sched,
            progress=progress,
            train_ds=StageDataset(base_train, stage.transform, config.seed, sid, train=True),
            val_ds=StageDataset(base_val, stage.transform, config.seed, sid, train=False),
            collator=Collator(config),
            bar=bar,
        )
        run.batches = self._epoch_iter(run, progress.epoch, progress.batch_in_epoch)
        run.saved = resume_from
        return run

    def _epoch_iter(self, run: StageRun, epoch: int, skip: int) -> Iterator[Batch]:
        """The micro-batches of `epoch` after the first `skip` (those a resumed run has already trained on)."""
        run.train_ds.epoch = epoch
        seed, micro = self.config.seed + STAGE_IDS[run.stage.name], self._micro_batch()
        return iter(self._loader(run.train_ds, self._batches(run.train_ds, seed, epoch, skip, micro), run.collator))

    def _next_batch(self, run: StageRun) -> Batch:
        """The next micro-batch on the device, starting the next epoch when this one is used up; the time spent
        waiting for it counts towards `data_wait_frac`."""
        t0 = time.perf_counter()
        try:
            batch = next(run.batches)
        except StopIteration:
            run.progress.epoch, run.progress.batch_in_epoch = run.progress.epoch + 1, 0
            run.batches = self._epoch_iter(run, run.progress.epoch, 0)
            batch = next(run.batches)
        batch = batch.to(self.dist.device)
        run.wait_s += time.perf_counter() - t0
        run.progress.batch_in_epoch += 1
        return batch

    def _train_step(self, run: StageRun) -> StepResult:
        """One optimizer step over `grad_accum` micro-batches; DDP synchronises gradients on the last only."""
        accum, dist = self.config.optim.grad_accum, self.dist
        total = torch.zeros((), device=dist.device)
        match, n_match = torch.zeros(2, device=dist.device), 0
        turn, n_turn = torch.zeros(2, device=dist.device), 0
        for micro_i in range(accum):
            batch = self._next_batch(run)
            sync = micro_i == accum - 1 or not dist.enabled
            with contextlib.nullcontext() if sync else run.model.no_sync(), autocast(self.precision, dist.device):
                out = run.model(batch, attention=run.stage.attention)
            (out.objective / accum).backward()
            total += out.loss.detach() / accum
            if out.match_loss is not None:
                match += torch.stack([out.match_loss.detach(), out.match_accuracy])
                n_match += 1
            if out.turn_loss is not None:
                turn += torch.stack([out.turn_loss.detach(), out.turn_accuracy])
                n_turn += 1
        grad_norm = torch.nn.utils.clip_grad_norm_(run.params, self.config.optim.grad_clip)
        # One host read for both (the norm was read alone before): a non-finite value stops the run before the
        # optimizer writes it into the weights, so no NaN checkpoint is ever saved.
        norm, loss = torch.stack([grad_norm.float(), total.float()]).tolist()
        if not (math.isfinite(norm) and math.isfinite(loss)):
            self._diverged(run, loss, norm)
        lr = run.sched.get_last_lr()[0]  # the LR this step used, before the schedule moves on
        run.opt.step()
        run.sched.step()
        run.opt.zero_grad(set_to_none=True)
        run.progress.step += 1
        run.n_log += 1
        run.bar.update(1)
        return StepResult(total, norm, lr, match / n_match if n_match else None, turn / n_turn if n_turn else None)

    def _diverged(self, run: StageRun, loss: float, norm: float) -> None:
        """Stop at the first non-finite loss or gradient norm (a too-high learning rate, bad data), naming the
        stage, the step and the last checkpoint saved before it, instead of training on and saving NaN weights."""
        step, last = run.progress.step + 1, run.saved
        raise DivergedError(
            f"training diverged: {'loss' if not math.isfinite(loss) else 'gradient norm'} is "
            f"{loss if not math.isfinite(loss) else norm} at {run.stage.name} step {step}/{run.stage.steps} "
            f"(optim.lr={self.config.optim.lr:g}); nothing after it was saved, "
            + (f"the last checkpoint is {last}" if last else "no checkpoint of this stage was saved")
            + "; lower optim.lr (or raise optim.warmup_fraction) and train into a new `out`"
        )

    def _after_step(self, run: StageRun, result: StepResult, logger: Logger) -> None:
        """What follows an optimizer step: its metrics record, validation, one checkpoint when anything asks
        for one, and the exit a SIGTERM / Ctrl-C asked for once that checkpoint is on disk."""
        step, log, last = run.progress.step, self.config.log, run.progress.step == run.stage.steps
        if step % memory.TRIM_EVERY == 0:
            memory.release_freed_memory()
        if step % log.log_every == 0 or last:
            self._log_step(run, result, logger)
        improved = (step % log.eval_every == 0 or last) and self._validate_step(run, logger)
        stopping = self.stop.signum is not None
        if step % log.checkpoint_every == 0 or last or improved or stopping:
            path = self._checkpoint(run, best=improved)
            if stopping:
                self._stop(run, path)

    def _log_step(self, run: StageRun, result: StepResult, logger: Logger) -> None:
        """One metrics record: the loss of this step (mean over ranks) and the throughput since the last one."""
        mean_loss = float(distributed.all_reduce_mean(result.loss, self.dist))
        dt = time.perf_counter() - run.t_log
        samples = run.n_log * self.config.optim.batch_size  # the global batch: every rank, every micro-batch
        rate = samples / dt if dt > 0 else 0.0
        values = {
            "loss": mean_loss,
            "lr": result.lr,
            "grad_norm": result.grad_norm,
            "samples_per_s": rate,
            "data_wait_frac": run.wait_s / dt if dt else 0.0,
        }
        if result.match is not None:  # this rank's: a rank may have had no targets in its batch
            values["match_loss"], values["match_accuracy"] = (float(x) for x in result.match)
        if result.turn is not None:
            values["turn_loss"], values["turn_accuracy"] = (float(x) for x in result.turn)
        logger.log(run.stage.name, run.progress.step, values)
        run.bar.set_postfix(loss=f"{mean_loss:.4f}", lr=f"{result.lr:.2e}", sps=f"{rate:.1f}")
        run.wait_s, run.t_log, run.n_log = 0.0, time.perf_counter(), 0

    def _validate_step(self, run: StageRun, logger: Logger) -> bool:
        """Log the validation loss; True when it is the stage's best so far (the checkpoint becomes `best`)."""
        result = self._validate(run.policy, run.val_ds, run.collator, run.stage)
        run.model.train()
        if result is None:
            return False
        val, by_task = result
        step = run.progress.step
        logger.log(run.stage.name, step, {"val_loss": val, **{f"val_loss/{t}": v for t, v in by_task.items()}})
        if self.dist.is_main:
            run.bar.write(f"{run.stage.name} step {step}: val_loss {val:.4f}")
        improved = run.progress.best_val_loss is None or val < run.progress.best_val_loss
        run.progress.best_val_loss = val if improved else run.progress.best_val_loss
        return improved

    def _checkpoint(self, run: StageRun, best: bool) -> Path:
        """The one place a stage saves: `final` after the last step, else `step_XXXXXXXX` (older ones pruned to
        `log.keep_last`), copied to `best` when validation improved. Rank 0 writes; every rank waits for it."""
        progress, config = run.progress, self.config
        progress.done = progress.step == run.stage.steps
        path = run.dir / ckpt.FINAL if progress.done else ckpt.step_dir(run.dir, progress.step)
        if self.dist.is_main:
            ckpt.save_checkpoint(path, run.policy, config, run.opt, run.sched, progress)
            if best:
                ckpt.copy_as(path, run.dir / ckpt.BEST)
            ckpt.prune(run.dir, config.log.keep_last)
        distributed.barrier(self.dist)
        run.saved = path
        return path

    def _stop(self, run: StageRun, path: Path) -> None:
        """Exit with 128 + the signal number after a SIGTERM / Ctrl-C, naming the checkpoint to resume from."""
        signum = self.stop.signum
        assert signum is not None
        if self.dist.is_main:
            run.bar.close()
            print(
                f"midas train: {signal.Signals(signum).name}: saved checkpoint {path} at {run.stage.name} "
                f"step {run.progress.step}/{run.stage.steps}; continue with --resume",
                file=sys.stderr,
                flush=True,
            )
        raise SystemExit(128 + signum)

    @torch.no_grad()
    def _validate(
        self, model: torch.nn.Module, ds: StageDataset, collator: Collator, stage: Stage
    ) -> tuple[float, dict[str, float]] | None:
        """Mean loss over the first `val_batches` batches of the held-out trajectories (fixed order, no
        augmentation), averaged over ranks, and each task's loss per action token over the same trajectories;
        None when the split is empty."""
        if len(ds) == 0:
            return None
        micro = self._micro_batch()
        order = list(range(len(ds)))[self.dist.rank :: self.dist.world_size]
        batches = [order[k : k + micro] for k in range(0, len(order), micro)][: self.config.log.val_batches]
        model.eval()
        device = self.dist.device
        names = sorted(set(ds.tasks))  # every rank holds the same split, so the same names in the same order
        per_task = torch.zeros(len(names), 2, device=device)  # summed token loss, token count
        total = torch.zeros((), device=device)
        for indices, batch in zip(batches, self._loader(ds, batches, collator)):
            batch = batch.to(device)
            with autocast(self.precision, device):
                out = model(batch, attention=stage.attention)
            total += out.loss.float()
            rows = torch.tensor([names.index(ds.tasks[i]) for i in indices], device=device)
            per_task.index_add_(0, rows, torch.stack([out.trajectory_loss, out.trajectory_tokens], dim=1))
        mean = float(distributed.all_reduce_mean(total / max(len(batches), 1), self.dist))
        per_task = distributed.all_reduce_mean(per_task, self.dist)  # a mean of sums keeps each task's ratio
        return mean, {t: float(s / c) for t, (s, c) in zip(names, per_task.tolist()) if c > 0}


def is_loader_death(err: RuntimeError) -> bool:
    """Whether torch raised `err` because a DataLoader worker process died (the OS killed it, a segfault): torch
    says so only in its message, raised from `next()` or from its SIGCHLD handler wherever the step was."""
    return str(err).startswith("DataLoader worker (pid")


def train(config: TrainConfig, *, resume: bool = False) -> Path:
    """Run every enabled stage of `config`; returns the final checkpoint directory of the last stage."""
    return Trainer(config, resume=resume).run()
