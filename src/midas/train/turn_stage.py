"""The turn stage (`TrainConfig.turn`, ours): the turn's own crop ViT and head trained alone on T9 twist's
before/after pictures, every other weight frozen, the prompt embedded and nothing else run.

Why alone and why this recipe: inside fine-tuning the turn loss never left its prior (2.40 = ln 11), at weight 0.1
on the full suite or 1.0 on twist alone, on the shared or on its own features; trained alone at batch 32 and LR 1e-3
it sits on that prior for ~600 steps and then learns, to 92% of held-out pairs by step 2000, and the fine-tuned
policy then places T9's turn (docs/policy.md, "A turn stage first"). One loop for the trainer's stage and for
`benchmarks/turn_accuracy.py --train`."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from midas.data.reader import TrajectoryDataset
from midas.policy import ActionTokenizer, Policy, PromptTokenizer
from midas.policy.collate import collate

TURN_MODULES = ("turn_head.", "turn_vit.")  # parameter-name prefixes of what the stage trains


def train_turn(
    policy: Policy,
    data: TrajectoryDataset,
    steps: int,
    batch_size: int,
    lr: float,
    seed: int,
    on_step: Callable[[int, float, float], None] | None = None,
) -> torch.optim.Optimizer:
    """AdamW at constant `lr` on the parameters named by TURN_MODULES for `steps` batches of `batch_size` twist
    trajectories drawn with replacement (seeded), the turn loss of the prompt embedding alone; the other weights get
    no gradient and stay as they are. `on_step(step, turn loss, turn accuracy)` after every step. Returns the
    optimizer (its state goes into the stage's checkpoint)."""
    if policy.turn_head is None:
        raise ValueError("the policy has no turn head (policy.turn_weight = 0 and turn_inject off)")
    own = [p for n, p in policy.named_parameters() if n.startswith(TURN_MODULES)]
    frozen = {n: p.requires_grad for n, p in policy.named_parameters()}
    for n, p in policy.named_parameters():
        p.requires_grad_(n.startswith(TURN_MODULES))
    tokenize = ActionTokenizer(action_dims=policy.config.action_dims), PromptTokenizer.from_config(policy.config)
    opt = torch.optim.AdamW(own, lr=lr)
    rng = np.random.default_rng(seed)
    try:
        for step in range(1, steps + 1):
            policy.train()  # `on_step` may have evaluated it
            batch = collate([data[int(i)] for i in rng.integers(0, len(data), batch_size)], *tokenize)
            loss, accuracy = policy._turn_loss(policy._embed_prompt(batch.prompt, match=False)[2], batch)
            loss.backward()
            opt.step()
            opt.zero_grad(set_to_none=True)
            if on_step is not None:
                on_step(step, loss.item(), float(accuracy))
    finally:
        for n, p in policy.named_parameters():
            p.requires_grad_(frozen[n])
    return opt
