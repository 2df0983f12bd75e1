"""Training throughput on this machine: steps/s, samples/s and the share of step time spent waiting on data.

Runs the real trainer loop pieces (StageDataset -> DataLoader workers -> collate -> forward/backward/AdamW) on
an on-disk dataset (`--data`, e.g. one made by `midas data generate`) or, by default, on a tiny synthetic HDF5
dataset written to a temp dir. Goal: data wait <= 10% of step time.

    python benchmarks/train_speed.py --presets 2M 4M 20M --precisions bf16 fp32 --steps 10 --batch 32
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["2M", "4M", "20M"])
    ap.add_argument("--precisions", nargs="+", default=["bf16", "fp32"])
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--data", default=None, help="dataset folder (default: a synthetic one in a temp dir)")
    ap.add_argument("--objective", default="inverse_dynamics", choices=["inverse_dynamics", "imitation"])
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from midas.data.reader import TrajectoryDataset
    from midas.policy.config import PRESETS
    from midas.policy.model import Policy
    from midas.train.config import TrainConfig
    from midas.train.loop import Collator, StageDataset, _autocast
    from midas.train.objectives import SampleTransform

    data = args.data
    if data is None:
        from test_train_helpers import write_tiny_dataset

        data = write_tiny_dataset(tempfile.mkdtemp(prefix="midas-bench-"), n=max(64, args.batch * 2), shard_size=32)
    base = TrajectoryDataset(data)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    print(f"device {device}, threads {args.threads}, batch {args.batch}, workers {args.workers}, {len(base)} "
          f"trajectories from {data}")
    print(f"{'preset':>6} {'prec':>5} {'steps/s':>8} {'samples/s':>10} {'data wait':>10}")
    for name in args.presets:
        for prec in args.precisions:
            cfg = TrainConfig(precision=prec, policy=dataclasses.replace(PRESETS[name]))
            ds = StageDataset(base, SampleTransform(args.objective == "inverse_dynamics"), 0, 1, True)
            loader = DataLoader(ds, batch_size=args.batch, shuffle=True, drop_last=True, collate_fn=Collator(cfg),
                                num_workers=args.workers, persistent_workers=args.workers > 0,
                                prefetch_factor=4 if args.workers else None)
            torch.manual_seed(0)
            policy = Policy(cfg.policy).to(device).train()
            opt = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-4)
            it, wait, t_start = iter(loader), 0.0, 0.0
            for i in range(args.warmup + args.steps):
                if i == args.warmup:
                    wait, t_start = 0.0, time.perf_counter()
                t0 = time.perf_counter()
                try:
                    batch = next(it)
                except StopIteration:
                    it = iter(loader)
                    batch = next(it)
                batch = batch.to(device)
                wait += time.perf_counter() - t0
                with _autocast(cfg, device):
                    loss = policy(batch).loss
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
                opt.step()
                opt.zero_grad(set_to_none=True)
            if device.type == "cuda":
                torch.cuda.synchronize()
            dt = time.perf_counter() - t_start
            print(f"{name:>6} {prec:>5} {args.steps / dt:>8.2f} {args.steps * args.batch / dt:>10.1f} "
                  f"{100 * wait / dt:>9.1f}%", flush=True)


if __name__ == "__main__":
    main()
