"""Per-task, per-action-dimension accuracy of a checkpoint on a dataset split (teacher-forced).

    python benchmarks/action_accuracy.py CHECKPOINT DATASET [--split val] [--max 150] [--tasks T16,T17]
                                         [--by-step] [--objective inverse_dynamics]

Success rates say *that* a policy fails; this says *where*: for each task and each action dimension (pick x, y;
place x, y; place rotation z, w) the share of demonstration steps whose argmax bin is exact, within 2 and within 5
bins. It is how the object-encoder position problem (docs/results.md) was found: pick x stuck at chance while
place x, which can copy the teacher-forced pick token, looked fine. Note that exact-bin pick accuracy is capped
near 14% by the oracle itself (its pick point varies by ~3 cm around the object's centre); within 5 bins is the
column that tracks success. `--objective inverse_dynamics` scores the pretraining task instead: every trajectory
rewritten as training's inverse-dynamics stage sees it (`inverse_dynamics_sample`: its own observations as the
prompt's frames), which is how a pretrained checkpoint is read before any fine-tuning."""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import numpy as np
import torch

from benchmarks.common import add_checkpoint, add_tasks, task_names
from midas.data.reader import TrajectoryDataset
from midas.policy import ActionTokenizer, Policy, PromptTokenizer
from midas.policy.collate import collate
from midas.train.objectives import inverse_dynamics_sample

TOLERANCES = (0, 2, 5)


def accuracy(
    policy: Policy,
    dataset: str,
    split: str,
    max_trajectories: int,
    val_fraction: float,
    tasks: list[str] | None = None,
    by_step: bool = False,
    batch: int = 16,
    objective: str = "imitation",
) -> dict[str, np.ndarray]:
    """task -> array (len(TOLERANCES) + 1, D): row 0 the step count, then the hit counts per tolerance. by_step:
    keys "task step k" instead, because a multi-step task can fail at one step only (T17's first container).

    A policy trained with the matching loss (`policy.match_weight` > 0) also gets, per task, key "task match":
    [pairs, found], the prompt objects whose table object its matching picks out among step 0's (batches are of
    one task each for it, and `pairs` counts the prompt objects with a target, which `PolicyOutput.match_accuracy`
    averages over, less any target hidden in its view)."""
    policy.eval()
    actions = ActionTokenizer(action_dims=policy.config.action_dims)
    prompts = PromptTokenizer.from_config(policy.config)
    matching = policy.config.match_weight > 0  # only then does the forward pass score the matching (and need targets)
    data = TrajectoryDataset(dataset, tasks, split=split, val_fraction=val_fraction, scene_slots=matching)
    picked = list(range(len(data)))[:: max(1, len(data) // max_trajectories)]
    by_task = defaultdict(list)
    for i in picked:
        by_task[data.record(i).task].append(i)
    batches = [ids[k : k + batch] for ids in by_task.values() for k in range(0, len(ids), batch)]
    counts: dict[str, np.ndarray] = defaultdict(lambda: np.zeros((len(TOLERANCES) + 1, actions.n_dims)))
    with torch.no_grad():
        for idx in batches:
            samples = [data[i] for i in idx]
            if objective == "inverse_dynamics":
                samples = [inverse_dynamics_sample(s) for s in samples]
            b = collate(samples, actions, prompts, policy.config.max_prompt_tokens)
            out = policy(b)
            logits = out.logits
            if out.match_accuracy is not None:
                pairs = int(((b.prompt_match >= 0) & b.prompt_is_obj & b.prompt_valid).sum())
                c = counts.setdefault(f"{data.record(idx[0]).task} match", np.zeros((1, 2)))
                c[0] += (pairs, pairs * float(out.match_accuracy))
            for d, lg in enumerate(logits):
                err = (lg.argmax(-1) - b.actions[..., d]).abs()
                for row, (i, s) in enumerate(zip(idx, samples)):
                    task = data.record(i).task
                    parts = (
                        [(f"{task} step {t + 1}", slice(t, t + 1)) for t in range(s.n_steps)]
                        if by_step
                        else [(task, slice(0, s.n_steps))]
                    )
                    for key, span in parts:
                        c, e = counts[key], err[row, span]
                        c[0, d] += e.numel()
                        for k, tol in enumerate(TOLERANCES):
                            c[k + 1, d] += int((e <= tol).sum())
    return dict(counts)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_checkpoint(ap, required=True)
    ap.add_argument("dataset")
    ap.add_argument("--split", choices=["train", "val"], default="val")
    ap.add_argument("--val-fraction", type=float, default=0.05, help="as in the training config")
    ap.add_argument("--max", type=int, default=150, help="trajectories to read (evenly spaced)")
    add_tasks(ap, None, "comma list (names or T-numbers); default: every task")
    ap.add_argument("--by-step", action="store_true", help="one table per task and step index")
    ap.add_argument(
        "--objective",
        choices=["imitation", "inverse_dynamics"],
        default="imitation",
        help="the task's own prompt, or the pretraining rewrite (the trajectory's observations as the prompt)",
    )
    return ap


def main() -> None:
    args = parser().parse_args()
    tasks = None if args.tasks is None else task_names(args.tasks)
    torch.set_num_threads(2)
    policy = Policy.from_pretrained(args.checkpoint)
    names = [d.name for d in policy.dims]
    for task, c in sorted(
        accuracy(
            policy, args.dataset, args.split, args.max, args.val_fraction, tasks, args.by_step, objective=args.objective
        ).items()
    ):
        if task.endswith(" match"):
            print(f"{task}: {c[0, 1] / c[0, 0]:.0%} of {int(c[0, 0])} prompt objects find their table object")
            continue
        print(f"{task}  ({int(c[0, 0])} steps, {args.split} split)")
        print(f"  {'':>10}" + "".join(f"{n:>18}" for n in names))
        for k, tol in enumerate(TOLERANCES):
            label = "exact" if tol == 0 else f"within {tol}"
            print(f"  {label:>10}" + "".join(f"{v:>17.0%} " for v in c[k + 1] / c[0]))


if __name__ == "__main__":
    main()
