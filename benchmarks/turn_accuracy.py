"""How well does a policy's turn head name T9's turn on held-out trajectories? (`policy.turn_weight`, docs/policy.md)

    python benchmarks/turn_accuracy.py CHECKPOINT DATA [--split val|train|all] [--batch 16]

Reads the twist trajectories of DATA's `--split` side (the trainer's own split, val_fraction 0.05) with their turn
targets and scores the checkpoint's turn head two ways: per paired after-picture token (what `turn_accuracy` logs
in training), and per prompt, the class of the mean logits over its pairs (what `turn_inject` hands the decoder).
Chance is 1 in 11 (twist's angles, 30 to 330 degrees)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import torch

from benchmarks.common import add_checkpoint
from midas.data.reader import TrajectoryDataset
from midas.policy import ActionTokenizer, Policy, PromptTokenizer
from midas.policy.collate import collate


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_checkpoint(ap, help="a policy with a turn head", required=True)
    ap.add_argument("data")
    ap.add_argument("--split", default="val", choices=("train", "val", "all"))
    ap.add_argument("--batch", type=int, default=16)
    return ap


def main() -> None:
    args = parser().parse_args()
    torch.set_num_threads(2)
    policy = Policy.from_pretrained(args.checkpoint).eval()
    if policy.turn_head is None:
        raise SystemExit(f"{args.checkpoint}: this policy has no turn head (policy.turn_weight = 0, turn_inject off)")
    data = TrajectoryDataset(args.data, ["twist"], None if args.split == "all" else args.split, turns=True)
    actions, words = ActionTokenizer(action_dims=policy.config.action_dims), PromptTokenizer.from_config(policy.config)
    tokens = prompts = token_hits = prompt_hits = 0
    with torch.no_grad():
        for start in range(0, len(data), args.batch):
            batch = collate([data[i] for i in range(start, min(start + args.batch, len(data)))], actions, words)
            logits = policy._embed_prompt(batch.prompt, match=False)[2]
            use = (batch.prompt_pair >= 0) & batch.prompt_valid & batch.prompt_turn.any(-1)
            token_hits += int(batch.prompt_turn[use].gather(-1, logits[use].argmax(-1, keepdim=True)).sum())
            tokens += int(use.sum())
            per_prompt = logits.sum(1).argmax(-1)  # zeros off the pairs: the sum is over the pairs
            right = batch.prompt_turn[torch.arange(len(per_prompt)), use.float().argmax(1)]  # one pair's classes
            has = use.any(1)
            prompt_hits += int(right[has].gather(-1, per_prompt[has, None]).sum())
            prompts += int(has.sum())
    print(f"{args.checkpoint} on {len(data)} {args.split} trajectories of {args.data}:")
    print(f"| turn named | accuracy |\n|---|---|\n| per paired token ({tokens}) | {token_hits / max(tokens, 1):.0%} |")
    print(f"| per prompt, mean logits ({prompts}) | {prompt_hits / max(prompts, 1):.0%} |")


if __name__ == "__main__":
    main()
