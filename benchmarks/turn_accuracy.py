"""How well does a policy's turn head name T9's turn on held-out trajectories? (`policy.turn_weight`, docs/policy.md)

    python benchmarks/turn_accuracy.py CHECKPOINT DATA [--split val|train|all] [--batch 16]
        [--train STEPS [--lr 1e-3] [--train-batch 32] [--features match|own] [--every 250] [--save DIR]]

Reads the twist trajectories of DATA's `--split` side (the reader's split, val_fraction 0.05) with their turn
targets and scores the checkpoint's turn head two ways: per paired after-picture token (what `turn_accuracy` logs
in training), and per prompt, the class of the mean logits over its pairs (what `turn_inject` hands the decoder).
Chance is 1 in 11 (twist's angles, 30 to 330 degrees).

`--train STEPS` first trains the turn's own modules (the head, and under `--features own` its crop ViT; a checkpoint
without a head gets a fresh one, seeded) on the train side's twist trajectories with the turn loss alone, every
other weight frozen, printing the held-out per-token accuracy every `--every` steps. It asks what fine-tuning could
not show (docs/policy.md, "The screen"): can the policy's own path (stored crops, pairs, targets) teach the turn
with as much turn-only training as benchmarks/twist_probe.py's fresh ViT gets? `--save DIR` writes the policy with
the trained head, a fine-tuning init (`finetune.init=DIR`, with `policy.turn_inject=true` to hand the turn on)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import torch

from benchmarks.common import add_checkpoint
from midas.data.reader import TrajectoryDataset
from midas.policy import ActionTokenizer, Policy, PromptTokenizer
from midas.policy.collate import collate
from midas.policy.config import TURN_FEATURES
from midas.train.turn_stage import train_turn


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_checkpoint(ap, help="a policy (with a turn head, unless --train builds one)", required=True)
    ap.add_argument("data")
    ap.add_argument("--split", default="val", choices=("train", "val", "all"))
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--train", type=int, default=0, metavar="STEPS", help="train the turn modules alone first")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--train-batch", type=int, default=32)
    ap.add_argument("--features", choices=TURN_FEATURES, default=None, help="for a new head (default: match)")
    ap.add_argument("--every", type=int, default=250)
    ap.add_argument("--save", type=Path, default=None)
    return ap


def with_turn_head(policy: Policy, features: str | None) -> Policy:
    """`policy` itself if it has a turn head (and `features` is unset or its own), else a copy with a fresh head
    reading `features`, every other weight the checkpoint's. The copy has `turn_inject` on (its context map zero, so
    nothing changes until fine-tuning trains it): what `--save` writes is then a fine-tuning init for it as it is."""
    if policy.turn_head is not None and features in (None, policy.config.turn_features):
        return policy
    torch.manual_seed(0)
    config = dataclasses.replace(policy.config, turn_weight=max(policy.config.turn_weight, 1.0), turn_inject=True)
    turned = Policy(dataclasses.replace(config, turn_features=features or "match"), load_lm=False)
    result = turned.load_state_dict(
        {k: v for k, v in policy.state_dict().items() if not k.startswith("turn_")}, strict=False
    )
    assert all(k.startswith("turn_") for k in result.missing_keys) and not result.unexpected_keys, result
    return turned


def scores(policy: Policy, data: TrajectoryDataset, batch: int, tokenize: tuple) -> tuple[float, int, float, int]:
    """(per-token accuracy, tokens, per-prompt accuracy, prompts) of the turn head on every trajectory of `data`."""
    tokens = prompts = token_hits = prompt_hits = 0
    policy.eval()
    with torch.no_grad():
        for start in range(0, len(data), batch):
            b = collate([data[i] for i in range(start, min(start + batch, len(data)))], *tokenize)
            logits = policy._embed_prompt(b.prompt, match=False)[2]
            use = (b.prompt_pair >= 0) & b.prompt_valid & b.prompt_turn.any(-1)
            token_hits += int(b.prompt_turn[use].gather(-1, logits[use].argmax(-1, keepdim=True)).sum())
            tokens += int(use.sum())
            per_prompt = logits.sum(1).argmax(-1)  # zeros off the pairs: the sum is over the pairs
            right = b.prompt_turn[torch.arange(len(per_prompt)), use.float().argmax(1)]  # one pair's classes
            has = use.any(1)
            prompt_hits += int(right[has].gather(-1, per_prompt[has, None]).sum())
            prompts += int(has.sum())
    return token_hits / max(tokens, 1), tokens, prompt_hits / max(prompts, 1), prompts


def main() -> None:
    args = parser().parse_args()
    torch.set_num_threads(2)
    policy = Policy.from_pretrained(args.checkpoint)
    if args.train:
        policy = with_turn_head(policy, args.features)
    elif policy.turn_head is None:
        raise SystemExit(f"{args.checkpoint}: this policy has no turn head (policy.turn_weight = 0, turn_inject off)")
    data = TrajectoryDataset(args.data, ["twist"], None if args.split == "all" else args.split, turns=True)
    tokenize = ActionTokenizer(action_dims=policy.config.action_dims), PromptTokenizer.from_config(policy.config)
    if args.train:

        def report(step: int, loss: float, _accuracy: float) -> None:
            if step % args.every == 0 or step == args.train:
                held_out = scores(policy, data, args.batch, tokenize)[0]
                print(f"step {step}: turn loss {loss:.3f}, held-out per-token accuracy {held_out:.0%}", flush=True)

        train = TrajectoryDataset(args.data, ["twist"], "train", turns=True)
        train_turn(policy, train, args.train, args.train_batch, args.lr, seed=0, on_step=report)
        if args.save is not None:
            policy.save_pretrained(args.save, include_prompt_lm=False)
    token_acc, tokens, prompt_acc, prompts = scores(policy, data, args.batch, tokenize)
    print(f"{args.checkpoint} on {len(data)} {args.split} trajectories of {args.data}:")
    print(f"| turn named | accuracy |\n|---|---|\n| per paired token ({tokens}) | {token_acc:.0%} |")
    print(f"| per prompt, mean logits ({prompts}) | {prompt_acc:.0%} |")


if __name__ == "__main__":
    main()
