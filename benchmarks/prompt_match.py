"""Can T17's first container be found from its prompt picture alone? Nearest-neighbour matching of crops.

    python benchmarks/prompt_match.py [CHECKPOINT ...] [--episodes 40] [--level L1]

T17 pick_in_order_then_restore shows the first target container as a prompt picture; the scene holds six
containers of one shape, told apart by texture only. A policy must match the picture's object crop against the
scene's. This measures how well the crops themselves allow it: over the evaluation seeds, among the five candidate
containers (the start one excluded), how often the one nearest the prompt crop is the target, by the raw 32x32
crop (pixel distance), by its mean colour, and by the appearance features (crop ViT) of each checkpoint given. Chance
is 1 in 5. Why the raw crop is not enough: prompt pictures are rendered alone on white (as the original's), so a
hollow frame shows white through its middle in the picture and the table in the scene."""

from __future__ import annotations

import argparse

import torch

from midas.bench import make_env
from midas.data.objects import ObjectView, extract_objects, extract_prompt_asset
from midas.evaluate.runner import EVAL_SEED_BASE
from midas.policy import Policy

TASK = "pick_in_order_then_restore"


def episodes(n: int, level: str) -> list[tuple[ObjectView, ObjectView, int]]:
    """Per seed: (the five candidates' crops in the scene, the prompt's base_obj_1 crop, index of the target)."""
    out = []
    env = make_env(TASK, level)
    try:
        for i in range(n):
            obs, _ = env.reset(seed=EVAL_SEED_BASE + i)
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoints", nargs="*")
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--level", default="L1")
    args = ap.parse_args()
    torch.set_num_threads(2)
    data = episodes(args.episodes, args.level)
    features = {
        "raw crop": lambda c: c.float().flatten(1),
        "mean colour": lambda c: c.float().mean((-1, -2)),
    }
    for path in args.checkpoints:
        vit = Policy.from_pretrained(path).eval().object_encoder.vit
        features[f"crop ViT of {path}"] = lambda c, vit=vit: vit(c).detach()
    print(f"{TASK} {args.level}, {len(data)} episodes: the target is the nearest of 5 candidates (chance 20%)")
    print("| features | front | top |\n|---|---|---|")
    with torch.no_grad():
        for name, feature in features.items():
            front, top = hit_rate(data, feature)
            print(f"| {name} | {front:.0%} | {top:.0%} |")


if __name__ == "__main__":
    main()
