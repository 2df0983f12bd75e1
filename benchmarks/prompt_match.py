"""Can T17's first container be found from its prompt picture alone? Nearest-neighbour matching of crops.

    python benchmarks/prompt_match.py [CHECKPOINT ...] [--episodes-per-task 40] [--level L1] [--probe-episodes 400]

T17 pick_in_order_then_restore shows the first target container as a prompt picture; the scene holds six
containers of one shape, told apart by texture only. A policy must match the picture's object crop against the
scene's. This measures how well the crops themselves allow it: over the evaluation seeds, among the five candidate
containers (the start one excluded), how often the one nearest the prompt crop is the target, by the raw 32x32
crop (pixel distance), by its mean colour, and by the appearance features (crop ViT) of each checkpoint given. Chance
is 1 in 5. Why the raw crop is not enough: prompt pictures are rendered alone on white (as the original's), so a
hollow frame shows white through its middle in the picture and the table in the scene.

Below those rows, a *trained probe*: a fresh crop ViT of the 2M preset trained for this matching alone (cross-entropy
over the candidates' negative feature distances) on `--probe-episodes` training seeds, then scored on the same
evaluation seeds. It says what a direct matching signal can learn from these crops, which a policy trained on
actions gets only through T17's share of the loss: high, and an auxiliary matching loss is a lever; near the raw
crop's, and the crops themselves are the limit. For each checkpoint given, a *linear probe* trains only a linear map
on that checkpoint's crop ViT (frozen): high, and the policy's crop features still hold the matching that its
tokens do not pass on; low, and training took it out of the ViT itself. The same linear probe on an untrained ViT
of the preset is the yardstick."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import torch
import torch.nn.functional as F

from benchmarks.common import add_checkpoints, add_episodes_per_task, add_level
from midas.bench import make_env
from midas.contract import EVAL_SEED_BASE, TRAIN_SEED_BASE
from midas.data.objects import ObjectView, extract_objects, extract_prompt_asset
from midas.policy import Policy
from midas.policy.config import preset
from midas.policy.object_encoder import CropViT

TASK = "pick_in_order_then_restore"


def episodes(n: int, level: str, seed_base: int = EVAL_SEED_BASE) -> list[tuple[ObjectView, ObjectView, int]]:
    """Per seed: (the five candidates' crops in the scene, the prompt's base_obj_1 crop, index of the target)."""
    out = []
    env = make_env(TASK, level)
    try:
        for i in range(n):
            obs, _ = env.reset(seed=seed_base + i)
            task = env.unwrapped.task
            start, target = task.goals[-1].body_id, task.goals[0].body_id
            candidates = [c.body_id for c in task.containers if c.body_id != start]
            scene = extract_objects(obs["rgb"], obs["segm"], candidates)
            out.append((scene, extract_prompt_asset(env.prompt_assets["base_obj_1"]), candidates.index(target)))
    finally:
        env.close()
    return out


def hit_rate(data: list, feature) -> list[float]:
    """Share of episodes whose nearest candidate (L2 in `feature` space) is the target, per view."""
    rates = []
    for view in (0, 1):
        hits = 0
        for scene, prompt, target in data:
            f = feature(torch.from_numpy(scene.crops[:, view]))
            q = feature(torch.from_numpy(prompt.crops[:1, view]))
            hits += int(torch.cdist(q, f).argmin()) == target
        rates.append(hits / len(data))
    return rates


def trained_probe(
    train: list, view: int, steps: int, frozen: CropViT | None = None, batch: int = 32, seed: int = 0
) -> torch.nn.Module:
    """A model trained on `train` (one view) to put the prompt crop nearest its target: a fresh 2M-preset crop ViT,
    or, given `frozen`, a linear map (identity at the start) on that ViT's features, the ViT left as it is, which
    asks whether a trained policy's crop features still hold the matching."""
    torch.manual_seed(seed)
    if frozen is None:
        cfg = preset("2M")
        vit = CropViT(cfg.vit_width, cfg.vit_layers, cfg.vit_heads, dropout=0.0)
        trained = list(vit.parameters())
    else:
        head = torch.nn.Linear(frozen.ln_post.normalized_shape[0], frozen.ln_post.normalized_shape[0])
        torch.nn.init.eye_(head.weight)
        torch.nn.init.zeros_(head.bias)
        vit = torch.nn.Sequential(frozen.eval().requires_grad_(False), head)
        trained = list(head.parameters())
    opt = torch.optim.AdamW(trained, lr=1e-3)
    scenes = torch.stack([torch.from_numpy(s.crops[:, view]) for s, _, _ in train])  # (N, 5, 3, 32, 32)
    prompts = torch.stack([torch.from_numpy(p.crops[0, view]) for _, p, _ in train])  # (N, 3, 32, 32)
    targets = torch.tensor([t for _, _, t in train])
    for _ in range(steps):
        idx = torch.randint(len(train), (batch,))
        f = vit(scenes[idx].flatten(0, 1)).view(batch, scenes.shape[1], -1)
        q = vit(prompts[idx])[:, None]
        loss = F.cross_entropy(-torch.cdist(q, f)[:, 0], targets[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    return vit.eval()


def probe_rates(train: list, test: list, steps: int, frozen: CropViT | None = None) -> list[float]:
    """Hit rate on `test`, per view, of a probe trained on `train` for that view."""
    rates = []
    for view in (0, 1):
        vit = trained_probe(train, view, steps, frozen)
        with torch.no_grad():
            rates.append(hit_rate(test, lambda c, vit=vit: vit(c))[view])
    return rates


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_checkpoints(ap, "policies whose crop ViT is scored and probed")
    add_episodes_per_task(ap, 40, "evaluation seeds scored")
    add_level(ap)
    ap.add_argument("--probe-episodes", type=int, default=400, help="training seeds of the trained probe (0: none)")
    ap.add_argument("--probe-steps", type=int, default=300)
    return ap


def main() -> None:
    args = parser().parse_args()
    torch.set_num_threads(2)
    data = episodes(args.episodes_per_task, args.level)
    features = {
        "raw crop": lambda c: c.float().flatten(1),
        "mean colour": lambda c: c.float().mean((-1, -2)),
    }
    vits = {path: Policy.from_pretrained(path).eval().object_encoder.vit for path in args.checkpoints}
    for path, vit in vits.items():
        features[f"crop ViT of {path}"] = lambda c, vit=vit: vit(c).detach()
    print(f"{TASK} {args.level}, {len(data)} episodes: the target is the nearest of 5 candidates (chance 20%)")
    print("| features | front | top |\n|---|---|---|")
    with torch.no_grad():
        for name, feature in features.items():
            front, top = hit_rate(data, feature)
            print(f"| {name} | {front:.0%} | {top:.0%} |")
    if args.probe_episodes:
        train = episodes(args.probe_episodes, args.level, TRAIN_SEED_BASE)
        torch.manual_seed(1)
        cfg = preset("2M")
        untrained = CropViT(cfg.vit_width, cfg.vit_layers, cfg.vit_heads, dropout=0.0)  # the linear probes' yardstick
        probes = {"trained probe": None, "linear probe on an untrained crop ViT": untrained}
        probes |= {f"linear probe on the crop ViT of {p}": v for p, v in vits.items()}
        for name, frozen in probes.items():
            front, top = probe_rates(train, data, args.probe_steps, frozen)
            print(
                f"| {name} ({args.probe_episodes} training seeds, {args.probe_steps} steps) | {front:.0%} | {top:.0%} |"
            )


if __name__ == "__main__":
    main()
