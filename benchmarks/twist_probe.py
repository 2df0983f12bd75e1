"""Can T9's twist angle be read from its prompt pictures? Probes trained on the before/after demonstrations.

    python benchmarks/twist_probe.py [CHECKPOINT ...] [--episodes-per-task 200] [--probe-episodes 3000] [--steps 2000]

T9 twist defines "twist" by three pictures of an object before and after a rotation by an unstated angle (one of
11, 30 to 330 degrees); the policy must read the angle from them. Every trained policy here places T9's rotation
within 5 bins in only 15-26% of teacher-forced steps, and sees boxes only (its fusion MLP is dead,
docs/policy.md). This asks what the pictures allow: two probes trained on `--probe-episodes` training seeds to
name the angle, scored on the evaluation seeds. The *box probe* reads only the demonstrations' bounding boxes
(before and after, both views), which is what a texture-blind policy has; the *crop probe* reads their crops
through a fresh crop ViT of the 2M preset. Each reads one demonstration through an MLP (the angle is a difference
between the two pictures, which a linear map of their features cannot take) and averages the three's logits.
Chance is 1 in 11. Generating the default 3000 training seeds takes ~2.5 min on 2 cores; with 800 of them the crop
probe fits its training seeds and names 25% of the evaluation ones, so the default is large on purpose.

For each CHECKPOINT, the same crop probe reads that policy's own crop ViT, frozen (only the MLP head learns), beside
the same on a frozen untrained ViT as the yardstick: high, and the policy's crop features hold the angle that its
actions do not use (the released policy places T9's rotation within 5 bins in 15% of teacher-forced steps), so the
lever is handing the decoder the turn, as the matched context handed it T17's container; near the yardstick, and
the features must first be taught it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from benchmarks.common import add_checkpoints, add_episodes_per_task, add_level
from midas.bench import make_env
from midas.bench.tasks.twist import ANGLES, N_DEMOS
from midas.contract import EVAL_SEED_BASE, TRAIN_SEED_BASE
from midas.data.objects import extract_prompt_asset
from midas.policy import Policy
from midas.policy.config import preset
from midas.policy.object_encoder import BBOX_SCALE, CropViT

TASK = "twist"


def episodes(n: int, level: str, seed_base: int = EVAL_SEED_BASE) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """Per seed: (crops uint8 (demos, before/after, views, 3, 32, 32), boxes (demos, 2, views, 4), angle index)."""
    out = []
    env = make_env(TASK, level)
    try:
        for i in range(n):
            env.reset(seed=seed_base + i)
            views = [
                [extract_prompt_asset(env.prompt_assets[f"{when}_twist_{k}"]) for when in ("before", "after")]
                for k in range(1, N_DEMOS + 1)
            ]
            crops = np.stack([np.stack([v.crops[0] for v in pair]) for pair in views])
            boxes = np.stack([np.stack([v.bboxes[0] for v in pair]) for pair in views]).astype(np.float32)
            out.append((crops, boxes, ANGLES.index(env.unwrapped.task.angle)))
    finally:
        env.close()
    return out


class BoxProbe(nn.Module):
    """Angle logits from one demonstration's boxes (before and after, both views), as a box-only policy sees it."""

    def __init__(self, hidden: int = 64) -> None:
        super().__init__()
        self.register_buffer("scale", torch.tensor(BBOX_SCALE), persistent=False)
        self.mlp = nn.Sequential(nn.Linear(16, hidden), nn.GELU(), nn.Linear(hidden, len(ANGLES)))

    def forward(self, crops: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
        """boxes (B, demos, 2, views, 4) -> logits (B, demos, angles); crops unused."""
        return self.mlp((boxes / self.scale).flatten(2))


class CropProbe(nn.Module):
    """Angle logits from one demonstration's crops (before and after, both views) through a fresh crop ViT, or
    through `frozen` (a trained policy's crop ViT, left as it is: only the head learns)."""

    def __init__(self, frozen: CropViT | None = None) -> None:
        super().__init__()
        cfg = preset("2M")
        self.vit = CropViT(cfg.vit_width, cfg.vit_layers, cfg.vit_heads, dropout=0.0) if frozen is None else frozen
        self.frozen = frozen is not None
        if self.frozen:
            self.vit.eval().requires_grad_(False)
        width = self.vit.ln_post.normalized_shape[0]
        self.head = nn.Sequential(nn.Linear(4 * width, 256), nn.GELU(), nn.Linear(256, len(ANGLES)))

    def train(self, mode: bool = True) -> CropProbe:
        """A frozen ViT stays in eval mode (no dropout) while the head trains."""
        super().train(mode)
        if self.frozen:
            self.vit.eval()
        return self

    def forward(self, crops: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
        """crops (B, demos, 2, views, 3, 32, 32) -> logits (B, demos, angles); boxes unused."""
        f = self.vit(crops.flatten(0, 3)).view(*crops.shape[:4], -1)
        return self.head(f.flatten(2))


def accuracy(probe: nn.Module, data: list) -> float:
    """Share of episodes whose angle is the argmax of the probe's logits averaged over the demonstrations."""
    crops, boxes, angles = _tensors(data)
    with torch.no_grad():
        return float((probe(crops, boxes).mean(1).argmax(-1) == angles).float().mean())


def train_probe(probe: nn.Module, train: list, steps: int, batch: int = 32, seed: int = 0) -> nn.Module:
    """Cross-entropy on the demonstration-averaged logits, AdamW at 1e-3."""
    torch.manual_seed(seed)
    crops, boxes, angles = _tensors(train)
    opt = torch.optim.AdamW([p for p in probe.parameters() if p.requires_grad], lr=1e-3)
    for _ in range(steps):
        idx = torch.randint(len(train), (batch,))
        loss = F.cross_entropy(probe(crops[idx], boxes[idx]).mean(1), angles[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    return probe.eval()


def _tensors(data: list) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    crops = torch.from_numpy(np.stack([c for c, _, _ in data]))
    boxes = torch.from_numpy(np.stack([b for _, b, _ in data]))
    return crops, boxes, torch.tensor([a for _, _, a in data])


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_checkpoints(ap, "policies whose frozen crop ViT a probe reads")
    add_episodes_per_task(ap, 200, "evaluation seeds scored")
    ap.add_argument("--probe-episodes", type=int, default=3000, help="training seeds the probes learn from")
    ap.add_argument("--steps", type=int, default=2000)
    add_level(ap)
    return ap


def main() -> None:
    args = parser().parse_args()
    torch.set_num_threads(2)
    test, train = (
        episodes(args.episodes_per_task, args.level),
        episodes(args.probe_episodes, args.level, TRAIN_SEED_BASE),
    )
    print(f"{TASK} {args.level}: the angle (1 of {len(ANGLES)}) named from the 3 demonstrations, {len(test)} seeds")
    print(f"| probe ({args.probe_episodes} training seeds, {args.steps} steps) | accuracy |\n|---|---|")
    torch.manual_seed(0)
    probes = {"boxes only": BoxProbe(), "crops (fresh 2M crop ViT)": CropProbe()}
    if args.checkpoints:
        cfg = preset("2M")
        untrained = CropViT(cfg.vit_width, cfg.vit_layers, cfg.vit_heads, dropout=0.0)
        probes["crops (frozen untrained crop ViT, the yardstick)"] = CropProbe(untrained)
        for path in args.checkpoints:
            probes[f"crops (frozen crop ViT of {path})"] = CropProbe(Policy.from_pretrained(path).object_encoder.vit)
    for name, probe in probes.items():
        print(f"| {name} | {accuracy(train_probe(probe, train, args.steps), test):.0%} |")


if __name__ == "__main__":
    main()
