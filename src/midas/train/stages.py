"""The plan of a training run, without torch: which stages run (pretrain -> pretrain2 -> finetune), with how many
steps, which attention and sample transform, and the learning-rate schedule each stage follows.

Kept apart from the loop so `midas experiment plan` and `list` can count a row's steps without importing torch."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from midas.train.config import TrainConfig
from midas.train.objectives import SampleTransform

STAGE_IDS = {
    "pretrain": 1,
    "pretrain2": 2,
    "finetune": 3,
    "turn": 4,
}  # an id seeds a stage's data order: never renumber


@dataclass(frozen=True)
class Stage:
    name: str
    steps: int
    attention: str  # "causal" | "masked"
    transform: SampleTransform
    init: str | None = None  # "previous" (whole policy), "object_encoder" (two-step), a path, or None (fresh)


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
    if config.turn.steps > 0:  # the turn's own modules alone, before fine-tuning (midas.train.turn_stage)
        init = "previous" if stages else f.init
        stages.append(Stage("turn", config.turn.steps, "causal", SampleTransform(False), init=init))
    if f.enabled:
        init = "previous" if stages else f.init
        t = SampleTransform(False, inverse_dynamics_prob=f.inverse_dynamics_prob, modified_ft_prob=f.modified_ft_prob)
        stages.append(Stage("finetune", f.steps, "causal", t, init=init))
    return stages  # never empty: TrainConfig.validate refuses a config with both stages off


# Config fields a stage never reads, by stage: a pretraining stage sees nothing of fine-tuning or of the turn stage,
# the first one nothing of the second (its schedule is its own steps'), the turn stage nothing of fine-tuning. So a
# checkpoint of it stays valid when they change: a run can resume its pretraining under a changed fine-tuning
# section, and a row that differs from another only there can take that row's finished pretraining over
# (`midas.experiments.borrow`). tests/test_train_loop.py checks that a pretraining stage's weights are the same bit
# for bit when these fields change.
UNREAD_FIELDS: dict[str, frozenset[str]] = {
    "pretrain": frozenset({"finetune", "turn", "pretrain.two_step", "pretrain.two_step_steps"}),
    "pretrain2": frozenset({"finetune", "turn"}),
    "turn": frozenset({"finetune"}),
    "finetune": frozenset(),
}


def stage_done(run: Path, stage: str) -> bool:
    """A run's stage is finished when its final checkpoint's weights are on disk (`midas.train.checkpoint` writes
    them into a temp folder renamed at the end, so a half-written save never counts)."""
    return (run / stage / "final" / "model.safetensors").exists()


def lr_lambda(steps: int, warmup_fraction: float, lr: float, min_lr: float):
    """Linear warm-up over `warmup_fraction * steps` (step 0 already at lr / warm-up steps), then cosine from `lr`
    towards `min_lr`, which it would reach at step `steps` (one past the last).

    Kept rather than transformers' schedules, because neither gives the same LR at every step, and a changed LR
    would make a resumed run (its config unchanged, so check_config cannot notice) and every rerun with the same
    seed follow another loss curve than the runs already made (compared over the 103,160 / 51,580 / 200 / 12-step
    schedules of our configs): `get_cosine_with_min_lr_schedule_with_warmup` has the same cosine bit for bit but
    a warm-up one step behind (LR 0 at step 0: an optimizer step that moves nothing), and
    `get_cosine_with_min_lr_schedule_with_warmup_lr_rate` has this warm-up but its cosine one step ahead."""
    warmup = max(1, round(warmup_fraction * steps))
    floor = min_lr / lr

    def f(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        progress = min(1.0, (step - warmup) / max(1, steps - warmup))
        return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))

    return f
