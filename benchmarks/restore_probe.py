"""What a policy has of the start scene when it must put objects back (T5 rearrange_then_restore, teacher-forced).

    python benchmarks/restore_probe.py CHECKPOINT DATASET [--tasks T5] [--max 100] [--split all]

T5's last steps return each dragged object to where it stood in the episode's first observation, a place the
prompt never shows. The released policy's place accuracy falls at those steps (docs/results.md), so this asks
three things of its demonstrations, splitting steps into *restore* steps (the moved object ends within
`--restore-px` top-view pixels of its own step-0 box centre, the object's identity being its slot: slots follow
the episode's object ids at every step) and the others:

1. Teacher-forced place x/y within 5 bins, per kind of step.
2. Where the place-x read looks: the share of its attention, per decoder block and averaged over heads, on the
   step-0 tokens of the object being moved, on the other step-0 object tokens, on that object's current tokens,
   and on the prompt. (The decoder keeps every past observation: the training forward is one causal sequence of
   all steps, decoding keeps every chunk or its keys; there is no window.)
3. Could the decoder find "the same object at the start" by similarity? For the moved object's current token in
   each view, the nearest step-0 object of that view by cosine of the object token (position path included), of
   the crop ViT's features, and of the matching head's projection of them (a policy with one), is it the same
   slot? Chance is the mean of 1 / visible step-0 objects."""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import numpy as np
import torch
import torch.nn.functional as F

from benchmarks.common import add_checkpoint, add_tasks, task_names
from midas.data.reader import TrajectoryDataset
from midas.policy import ActionTokenizer, Policy, PromptTokenizer
from midas.policy.collate import collate
from midas.policy.object_encoder import encode_valid_parts

PLACE_X, PLACE_Y = 2, 3
TOP = 1  # the top view: its boxes are the table's plan


def restore_steps(sample, restore_px: float) -> list[tuple[int, int, bool]]:
    """Per step: (step, moved slot, restore?). The moved slot is the one whose top-view box centre moves most over
    the step; a restore step leaves it within `restore_px` of its step-0 centre after having left it."""
    box, mask = sample.obs_bboxes[..., TOP, :2], sample.obs_mask[..., TOP]
    out = []
    for t in range(sample.n_steps):
        both = mask[t] & mask[t + 1]
        moved = np.where(both, np.linalg.norm(box[t + 1] - box[t], axis=-1), -1.0)
        n = int(moved.argmax())
        home = bool(mask[0, n] and np.linalg.norm(box[t + 1, n] - box[0, n]) < restore_px and moved[n] > restore_px)
        out.append((t, n, home))
    return out


class AttentionTap:
    """Records each self-attention block's softmax weights (B, H, Lq, Lk) of one forward pass."""

    def __init__(self, policy: Policy) -> None:
        self.weights: list[torch.Tensor] = []
        self.handles = [b.attn.register_forward_hook(self._hook) for b in policy.decoder.blocks if not b.cross]

    def _hook(self, module, args, _output) -> None:
        x, source, mask, _cache = args
        q = module._heads(module.q(x))
        k = module._heads(module.kv(source).chunk(2, dim=-1)[0])
        scores = q @ k.transpose(-1, -2) / q.shape[-1] ** 0.5
        self.weights.append(scores.masked_fill(~mask.unsqueeze(1), float("-inf")).softmax(-1))

    def close(self) -> None:
        for h in self.handles:
            h.remove()


def probe(policy: Policy, dataset: str, tasks, split: str, max_n: int, restore_px: float) -> dict:
    policy.eval()
    actions = ActionTokenizer(action_dims=policy.config.action_dims)
    prompts = PromptTokenizer.from_config(policy.config)
    kw = {} if split == "all" else dict(split=split, val_fraction=0.05)
    data = TrajectoryDataset(dataset, tasks, **kw)
    picked = list(range(len(data)))[:: max(1, len(data) // max_n)][:max_n]
    acc = defaultdict(lambda: np.zeros(3))  # kind -> [steps, place x within 5, place y within 5]
    attn = defaultdict(lambda: np.zeros(5))  # (kind, block) -> [n, start self, start others, current self, prompt]
    near = defaultdict(lambda: np.zeros(2))  # (kind, feature) -> [n, same slot]
    chance = defaultdict(list)
    assert policy.config.variant == "midas", "the attention split assumes the prompt is the sequence's prefix"
    tap = AttentionTap(policy)
    try:
        with torch.no_grad():
            for i in picked:
                s = data[i]
                b = collate([s], actions, prompts, policy.config.max_prompt_tokens)
                tap.weights.clear()
                out = policy(b)
                steps = restore_steps(s, restore_px)
                # Sequence layout (one sample, so every prompt token is valid): [prompt][obs_t (V*N) acts_t (D)]...
                p, (n, v) = b.prompt_valid.shape[1], b.obs_mask.shape[2:]
                q_len, a_len = v * n, policy.n_action_tokens
                for t, slot, home in steps:
                    kind = "restore" if home else "other"
                    c = acc[kind]
                    c[0] += 1
                    for j, d in enumerate((PLACE_X, PLACE_Y)):
                        c[1 + j] += int(abs(int(out.logits[d][0, t].argmax()) - int(b.actions[0, t, d])) <= 5)
                    start0 = p
                    step_t = p + t * (q_len + a_len)
                    query = step_t + q_len + PLACE_X - 1  # the token the place-x head reads
                    self0 = [start0 + vv * n + slot for vv in range(v) if b.obs_mask[0, 0, slot, vv]]
                    all0 = [start0 + vv * n + k for vv in range(v) for k in range(n) if b.obs_mask[0, 0, k, vv]]
                    self_t = [step_t + vv * n + slot for vv in range(v) if b.obs_mask[0, t, slot, vv]]
                    for blk, w in enumerate(tap.weights):
                        row = w[0, :, query].mean(0)
                        others = row[[k for k in all0 if k not in self0]].sum() if t > 0 else torch.tensor(0.0)
                        a = attn[kind, blk]
                        a += [1, float(row[self0].sum()), float(others), float(row[self_t].sum()), float(row[:p].sum())]
                    _nearest(policy, b, t, slot, kind, near, chance)
    finally:
        tap.close()
    return {"accuracy": dict(acc), "attention": dict(attn), "nearest": dict(near), "chance": dict(chance), "n": picked}


def _nearest(policy: Policy, b, t: int, slot: int, kind: str, near: dict, chance: dict) -> None:
    """Nearest step-0 object (same view) of the moved slot's step-t token, by each kind of feature."""
    obs = b.observations
    views = torch.arange(obs.mask.shape[-1])
    token, vit, _ = encode_valid_parts(policy.object_encoder, obs.crops, obs.bboxes, views, obs.mask)
    feats = {"token": token, "vit": vit}
    if policy.match_head is not None:
        feats["match_head"] = policy.match_head(vit)
    for vv in range(obs.mask.shape[-1]):
        visible0 = obs.mask[0, 0, :, vv]
        if not (obs.mask[0, t, slot, vv] and visible0[slot]) or visible0.sum() < 2:
            continue
        chance[kind].append(1.0 / float(visible0.sum()))
        for name, f in feats.items():
            sims = F.cosine_similarity(f[0, t, slot, vv][None].float(), f[0, 0, :, vv].float(), dim=-1)
            best = int(sims.masked_fill(~visible0, float("-inf")).argmax())
            c = near[kind, name]
            c += [1, int(best == slot)]


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_checkpoint(ap, required=True)
    ap.add_argument("dataset")
    add_tasks(ap, "T5")
    ap.add_argument("--split", choices=["train", "val", "all"], default="all")
    ap.add_argument("--max", type=int, default=100, help="trajectories to read (evenly spaced)")
    ap.add_argument("--restore-px", type=float, default=4.0, help="top-view pixels from the step-0 centre")
    return ap


def main() -> None:
    args = parser().parse_args()
    torch.set_num_threads(2)
    began = time.perf_counter()
    policy = Policy.from_pretrained(args.checkpoint)
    tasks = task_names(args.tasks)
    r = probe(policy, args.dataset, tasks, args.split, args.max, args.restore_px)
    print(f"{len(r['n'])} trajectories of {','.join(tasks)} ({args.split}), {time.perf_counter() - began:.0f} s")
    print("| steps | n | place x within 5 | place y within 5 |\n|---|---|---|---|")
    for kind, c in sorted(r["accuracy"].items()):
        print(f"| {kind} | {int(c[0])} | {c[1] / c[0]:.0%} | {c[2] / c[0]:.0%} |")
    print("\nplace-x read's attention (mean over heads)")
    print(
        "| steps | block | start: moved object | start: others | now: moved object | prompt |\n|---|---|---|---|---|---|"
    )
    for (kind, blk), a in sorted(r["attention"].items()):
        print(f"| {kind} | {blk} | " + " | ".join(f"{x / a[0]:.1%}" for x in a[1:]) + " |")
    print("\nnearest step-0 object of the moved object's token is itself")
    print("| steps | feature | n | same slot | chance |\n|---|---|---|---|---|")
    for (kind, name), c in sorted(r["nearest"].items()):
        print(f"| {kind} | {name} | {int(c[0])} | {c[1] / c[0]:.0%} | {np.mean(r['chance'][kind]):.0%} |")


if __name__ == "__main__":
    main()
