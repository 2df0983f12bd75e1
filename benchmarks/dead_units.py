"""Does appearance reach the policy? Dead hidden units per MLP, and how much an object token moves with its crop.

    python benchmarks/dead_units.py DATASET [CHECKPOINT ...] [--fresh 2M] [--trajectories 48]

Why: every full-suite policy trained with VIMA's ReLU object encoder ended with all hidden units of the fusion MLP
(crop features + box -> token) negative on every object, so no gradient reached them again and the token carried
the box alone (through the Fourier position path). Nothing in the loss curves showed it; success did, on the tasks
that need texture (T17's six same-shaped containers) and in L1 == L2 exactly. This reads held-out trajectories of
DATASET through each checkpoint and prints, per nonlinearity of the policy (ReLU or GELU), how many of its units are
positive on at least one input, and the *appearance share* of the object tokens: the mean distance between a token
and the token of the same box with another object's crop, over the mean distance of tokens from their mean (0 when
the crop cannot change a token)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import torch

from benchmarks.common import add_checkpoints
from midas.data.reader import TrajectoryDataset
from midas.policy import ActionTokenizer, Policy, PromptTokenizer
from midas.policy.collate import collate
from midas.policy.config import preset

NONLINEARITIES = (torch.nn.ReLU, torch.nn.GELU)


def alive_units(policy: Policy, samples: list, batch: int = 16) -> dict[str, tuple[int, int]]:
    """module name -> (units positive on some input, units), over teacher-forced passes of `samples`."""
    alive: dict[str, torch.Tensor] = {}

    def hook(name: str):
        def record(module: torch.nn.Module, inputs: tuple, output: torch.Tensor) -> None:
            positive = (inputs[0].reshape(-1, output.shape[-1]) > 0).any(0)
            alive[name] = alive[name] | positive if name in alive else positive

        return record

    handles = [m.register_forward_hook(hook(n)) for n, m in policy.named_modules() if isinstance(m, NONLINEARITIES)]
    actions = ActionTokenizer(action_dims=policy.config.action_dims)
    prompts = PromptTokenizer.from_config(policy.config)
    try:
        with torch.no_grad():
            for k in range(0, len(samples), batch):
                policy(collate(samples[k : k + batch], actions, prompts, policy.config.max_prompt_tokens))
    finally:
        for h in handles:
            h.remove()
    return {n: (int(a.sum()), a.numel()) for n, a in alive.items()}


def appearance_share(policy: Policy, samples: list, seed: int = 0) -> float:
    """Mean |token(crop, box) - token(other crop, same box)| / mean |token - mean token| over the first step's
    visible objects of `samples`, each view on its own (the encoder's box MLP and fusion are per view)."""
    crops, boxes, views = [], [], []
    for s in samples:
        mask = torch.from_numpy(s.obs_mask[0])  # (N, V) of the first step
        obj, view = mask.nonzero(as_tuple=True)
        crops.append(torch.from_numpy(s.obs_crops[0])[obj, view])
        boxes.append(torch.from_numpy(s.obs_bboxes[0])[obj, view])
        views.append(view)
    c, b, v = torch.cat(crops), torch.cat(boxes), torch.cat(views)
    g = torch.Generator().manual_seed(seed)
    moved, spread = [], []
    with torch.no_grad():
        for view in v.unique():
            idx = (v == view).nonzero(as_tuple=True)[0]
            other = idx[torch.randperm(len(idx), generator=g)]
            tokens = policy.object_encoder(c[idx], b[idx], v[idx])
            swapped = policy.object_encoder(c[other], b[idx], v[idx])
            moved.append((tokens - swapped).norm(dim=-1))
            spread.append((tokens - tokens.mean(0)).norm(dim=-1))
    return float(torch.cat(moved).mean() / torch.cat(spread).mean().clamp(min=1e-12))


def fresh_policy(name: str) -> Policy:
    """A newly initialised preset (seed 0): what training starts from."""
    torch.manual_seed(0)
    return Policy(preset(name))


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    add_checkpoints(ap, "policies whose units are counted")
    ap.add_argument("--fresh", default=None, help="also a newly initialised policy of this preset (seed 0)")
    ap.add_argument("--trajectories", type=int, default=48, help="held-out trajectories read (evenly spaced)")
    ap.add_argument("--val-fraction", type=float, default=0.02, help="as in the training config")
    return ap


def main() -> None:
    args = parser().parse_args()
    torch.set_num_threads(2)
    data = TrajectoryDataset(args.dataset, split="val", val_fraction=args.val_fraction)
    samples = [data[i] for i in range(0, len(data), max(1, len(data) // args.trajectories))][: args.trajectories]
    policies = [(path, lambda path=path: Policy.from_pretrained(path)) for path in args.checkpoints]
    if args.fresh:
        policies.append((f"fresh {args.fresh}", lambda: fresh_policy(args.fresh)))
    for name, build in policies:
        policy = build().eval()
        print(f"\n{name} (object_activation {policy.config.object_activation})")
        print(f"  appearance share of object tokens: {appearance_share(policy, samples):.3f}")
        for name, (alive, units) in alive_units(policy, samples).items():
            print(f"  {name:34s} {alive:4d} / {units:4d} units alive")


if __name__ == "__main__":
    main()
