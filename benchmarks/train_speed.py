"""Training throughput on this machine, on the full-suite task mix, with every FLOP counted and a step taken apart.

The timed loop is the trainer's own path: a `TrajectoryDataset` over real generated data of all 13 VIMA training
tasks, task-grouped batches (`midas.train.batching`, the trainer's default), the DataLoader with the trainer's
collate, forward / backward / grad clip / AdamW. Printed per preset and precision:

* trajectories/s and tokens/s (valid prompt tokens + valid observation/action tokens per second);
* FLOPs of one step by part, counted by torch's FlopCounterMode on each part run on its own with the batch's real
  inputs: the object-encoder ViT over prompt crops and over observation crops, the frozen prompt LM (forward, and
  backward to its input: the object tokens need that gradient), and the decoder + heads + loss as the rest of the
  full step; AdamW counted as 12 FLOPs per trainable parameter (it is elementwise, FlopCounterMode skips it);
* achieved TFLOP/s against fp32 and bf16 matmul peaks measured in the same run;
* wall time of one step by part (the same standalone runs, medians): data read, collate, each part's forward and
  backward, the rest of the forward/backward, the optimizer.

    python benchmarks/train_speed.py [--presets 2M 20M] [--precisions auto fp32] [--steps 30] [--batch 16]
                                     [--objective finetune|pretrain] [--data DIR] [--src OTHER_CHECKOUT/src]
                                     [--cache-gb GB] [--compile] [--tasks T1,T3,...] [--policy KEY=VALUE]

`--tasks` times a subset of the data's tasks (a task's batches cost what its prompt and trajectory lengths make
them). `--src` imports midas from another checkout (e.g. `git worktree add ../base bc7aa22`), so one session can
time two commits alternately with this same script (`--no-parts` times the loop only). `--cache-gb` fills the
sample cache (`data.cache_gb`) before the timed loop, so it times an epoch after the first. `--compile` times
the policy with its dense parts (decoder, prompt LM, crop ViT) compiled in place by torch.compile (inductor, dynamic
shapes); its one-off compile falls in the `--warmup` untimed steps, whose time is printed apart. It is a measurement,
not a trainer option: on the 2-core AVX2 CPU it did not speed up the trainer (docs/training.md). Without `--data` a 13-task
dataset of `--episodes-per-task` episodes per task is generated once under ~/.cache/midas/bench/. `--policy KEY=VALUE`
sets a policy config value on every preset, to time a switch (e.g. `lm_input_grad=false`) against the default in
one session."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import os
import statistics
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_episodes_per_task, comma_list


def matmul_peak(dtype: Any, n: int = 1024, reps: int = 5) -> float:
    """Best-of-`reps` GEMM TFLOP/s in `dtype`: the ceiling a step's achieved rate is compared with."""
    import torch

    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    a @ b
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * n**3 / best / 1e12


def default_data(episodes: int) -> str:
    from midas.bench.partitions import TRAIN_TASKS
    from midas.data.generate import generate

    out = Path.home() / ".cache" / "midas" / "bench" / f"train_speed-13x{episodes}"
    generate(str(out), partition="train", tasks=list(TRAIN_TASKS), episodes_per_task=episodes, workers=2)
    return str(out)


def autocast_of(cfg: Any, device: Any) -> Any:
    """The autocast context the trainer of the imported checkout uses for `cfg` (this one resolves the precision
    once per run in midas.train.precision; older ones, such as bc7aa22, had `midas.train.loop._autocast`)."""
    try:
        from midas.train.precision import autocast, resolve_precision
    except ImportError:
        from midas.train.loop import _autocast

        return _autocast(cfg, device)
    return autocast(resolve_precision(cfg.precision, device), device)


def counted(fn: Callable[[], Any]) -> tuple[Any, float, int]:
    """(result, seconds, FLOPs) of fn(); the FLOPs come from a second, counted run (counting slows it)."""
    from torch.utils.flop_counter import FlopCounterMode

    t0 = time.perf_counter()
    out = fn()
    dt = time.perf_counter() - t0
    with FlopCounterMode(display=False) as fc:
        fn()
    return out, dt, fc.get_total_flops()


def compile_parts(policy: Any) -> None:
    """torch.compile the policy's dense parts in place. Not the whole forward: `encode_valid` gathers the valid crops
    with a data-dependent `nonzero`, a graph break per call. In place (`nn.Module.compile`), so parameter names
    stay the eager policy's; `dynamic=True`, so a new batch or sequence length does not recompile."""
    for part in (policy.decoder, policy.prompt_encoder.lm, policy.object_encoder.vit):
        part.compile(dynamic=True)


def step_parts(policy: Any, batch: Any, ctx: Callable[[], Any]) -> tuple[dict[str, float], dict[str, int]]:
    """Seconds and FLOPs of each part of one training step, each run on its own with this batch's inputs."""
    import torch

    from midas.policy.object_encoder import encode_valid

    enc = policy.object_encoder
    sec: dict[str, float] = {}
    flop: dict[str, int] = {}

    def part(name: str, fn: Callable[[], Any]) -> Any:
        with ctx():
            out, sec[name], flop[name] = counted(fn)
        return out

    prompt_sel = batch.prompt_is_obj & batch.prompt_valid
    views = torch.arange(batch.obs_mask.shape[-1])
    prompt_obj = part(
        "prompt ViT fwd",
        lambda: encode_valid(enc, batch.prompt_crops, batch.prompt_bboxes, batch.prompt_views, prompt_sel),
    )
    part(
        "prompt ViT bwd",
        lambda: torch.autograd.grad(prompt_obj.sum(), list(enc.parameters()), retain_graph=True, allow_unused=True),
    )
    obj_in = prompt_obj.detach().requires_grad_()
    lm = policy.prompt_encoder
    lm_out = part("prompt LM fwd", lambda: lm(batch.prompt_ids, obj_in, batch.prompt_is_obj, batch.prompt_valid))
    part("prompt LM bwd", lambda: torch.autograd.grad(lm_out.float().sum(), [obj_in], retain_graph=True))
    obs = part("obs ViT fwd", lambda: encode_valid(enc, batch.obs_crops, batch.obs_bboxes, views, batch.obs_mask))
    part(
        "obs ViT bwd",
        lambda: torch.autograd.grad(obs.sum(), list(enc.parameters()), retain_graph=True, allow_unused=True),
    )
    out = part("full fwd", lambda: policy(batch))
    part("full bwd", lambda: out.loss.backward(retain_graph=True))  # leaves .grad for the optimizer's timing
    return sec, flop


def run(args: argparse.Namespace) -> None:
    import torch
    from torch.utils.data import DataLoader

    from midas.data.reader import TrajectoryDataset
    from midas.policy.config import PRESETS
    from midas.policy.model import Policy
    from midas.train.batching import epoch_batches
    from midas.train.config import TrainConfig
    from midas.train.dataset import Collator, StageDataset
    from midas.train.objectives import SampleTransform

    torch.set_num_threads(args.threads)
    data = args.data or default_data(args.episodes_per_task)
    cache = int(args.cache_gb * 2**30)
    base = TrajectoryDataset(
        data, split="train", val_fraction=0.02, tasks=args.tasks, **({"cache_bytes": cache} if cache else {})
    )
    if cache:  # the steady state of every epoch after the first: the timed batches find their samples cached
        t0 = time.perf_counter()
        for i in range(len(base)):
            base[i]
        print(f"sample cache: {base.cached_bytes / 2**20:.0f} MiB for {len(base._cache)} of {len(base)} trajectories, "
              f"filled in {time.perf_counter() - t0:.1f} s (the first epoch's reads)")  # fmt: skip
    peak32, peak16 = matmul_peak(torch.float32), matmul_peak(torch.bfloat16)
    cpu = torch.backends.cpu.get_cpu_capability()
    print(
        f"midas from {Path(sys.modules['midas'].__file__).parent}; CPU {cpu}, {args.threads} threads; batch "
        f"{args.batch}, {args.objective}, {len(base)} trajectories of {len({base.record(i).task for i in range(len(base))})} "
        f"tasks from {data}"
    )
    print(f"matmul peak (1024^3, best of 5): fp32 {peak32:.3f} TFLOP/s, bf16 {peak16:.3f} TFLOP/s")
    device = torch.device("cpu")
    for name in args.presets:
        for prec in args.precisions:
            cfg = TrainConfig(precision=prec, policy=dataclasses.replace(PRESETS[name], **dict(args.policy_set)))
            ds = StageDataset(base, SampleTransform(args.objective == "pretrain"), 0, 1, True)
            batches = epoch_batches(ds.tasks, args.batch, 1, 0, 0, 0, "task")[: args.warmup + args.steps]
            loader = DataLoader(
                ds,
                batch_sampler=batches,
                collate_fn=Collator(cfg),
                num_workers=args.workers,
                prefetch_factor=4 if args.workers else None,
            )
            torch.manual_seed(0)
            policy = Policy(cfg.policy).to(device).train()
            if args.compile:
                compile_parts(policy)
            params = [p for p in policy.parameters() if p.requires_grad]
            opt = torch.optim.AdamW(params, lr=cfg.optim.lr)
            resolved = "fp32" if isinstance(autocast_of(cfg, device), contextlib.nullcontext) else "bf16"
            times: list[float] = []
            waits: list[float] = []
            tokens = 0
            it = iter(loader)
            started, warm_s = time.perf_counter(), 0.0
            for i in range(len(batches)):
                t0 = time.perf_counter()
                batch = next(it)
                t1 = time.perf_counter()
                with autocast_of(cfg, device):
                    loss = policy(batch).loss
                loss.backward()
                torch.nn.utils.clip_grad_norm_(params, 1.0)
                opt.step()
                opt.zero_grad(set_to_none=True)
                if i == args.warmup - 1:
                    warm_s = time.perf_counter() - started
                if i >= args.warmup:
                    times.append(time.perf_counter() - t0)
                    waits.append(t1 - t0)
                    tokens += (
                        int(batch.prompt_valid.sum())
                        + int(batch.obs_mask.sum())
                        + int(batch.step_valid.sum()) * policy.n_action_tokens
                    )
            total = sum(times)
            print(
                f"\n{name} {prec}{' compiled' if args.compile else ''} (runs {resolved}): "
                f"{args.steps * args.batch / total:.1f} trajectories/s, {tokens / total:.0f} tokens/s, "
                f"{1000 * statistics.median(times):.0f} ms/step median, data wait {100 * sum(waits) / total:.1f}%; "
                f"{args.warmup} warm-up steps {warm_s:.1f} s"
            )
            if not args.parts:
                continue
            parts_sec: dict[str, list[float]] = defaultdict(list)
            parts_flop: dict[str, list[int]] = defaultdict(list)
            n = min(args.part_steps, len(batches))
            collator = Collator(cfg)
            for idx in batches[:n]:
                t0 = time.perf_counter()
                samples = [ds[j] for j in idx]
                t1 = time.perf_counter()
                batch = collator(samples)
                parts_sec["data read"].append(t1 - t0)
                parts_sec["collate"].append(time.perf_counter() - t1)
                sec, flop = step_parts(policy, batch, functools.partial(autocast_of, cfg, device))
                t2 = time.perf_counter()
                opt.step()
                parts_sec["optimizer"].append(time.perf_counter() - t2)
                opt.zero_grad(set_to_none=True)
                for k in sec:
                    parts_sec[k].append(sec[k])
                    parts_flop[k].append(flop[k])
            med = {k: statistics.median(v) for k, v in parts_sec.items()}
            fl = {k: statistics.mean(v) for k, v in parts_flop.items()}
            own = ("prompt ViT", "prompt LM", "obs ViT")
            for d in ("fwd", "bwd"):
                med[f"decoder+heads+rest {d}"] = med[f"full {d}"] - sum(med[f"{p} {d}"] for p in own)
                fl[f"decoder+heads+rest {d}"] = fl[f"full {d}"] - sum(fl[f"{p} {d}"] for p in own)
            n_params = sum(p.numel() for p in params)
            fl["optimizer"] = 12 * n_params
            step_flops = fl["full fwd"] + fl["full bwd"] + fl["optimizer"]
            step_sec = statistics.median(times)
            rows = [f"{p} {d}" for p in (*own, "decoder+heads+rest") for d in ("fwd", "bwd")] + ["optimizer"]
            print(
                f"  one step: {step_flops / 1e9:.2f} GFLOP ({n_params / 1e6:.2f}M trainable parameters); achieved "
                f"{step_flops / step_sec / 1e12:.3f} TFLOP/s = {100 * step_flops / step_sec / 1e12 / peak32:.0f}% of "
                f"the fp32 peak, {100 * step_flops / step_sec / 1e12 / peak16:.0f}% of the bf16 peak"
            )
            print(f"  {'part':<26}{'GFLOP':>8}{'share':>7}{'ms':>8}{'share':>7}{'TFLOP/s':>9}")
            for k in ["data read", "collate"] + rows:
                f = fl.get(k, 0)
                ms = 1000 * med[k]
                rate = f"{f / med[k] / 1e12:9.3f}" if f and med[k] > 0 else f"{'':9}"
                print(
                    f"  {k:<26}{f / 1e9:8.2f}{100 * f / step_flops:6.0f}%{ms:8.1f}"
                    f"{100 * med[k] / (step_sec + med['data read'] + med['collate']):6.0f}%{rate}"
                )


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["2M", "20M"])
    ap.add_argument("--precisions", nargs="+", default=["auto"], help="auto | bf16 | fp32 (auto: this checkout's rule)")
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--part-steps", type=int, default=8, help="batches the per-part breakdown averages over")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--workers", type=int, default=0, help="DataLoader workers (the full-suite scale uses 0)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--objective", default="finetune", choices=["finetune", "pretrain"])
    ap.add_argument("--data", default=None, help="dataset folder (default: a generated 13-task mix)")
    # names as the data stores them, not resolved here: resolving would import midas before --src can pick which
    ap.add_argument(
        "--tasks", type=comma_list, default=None, metavar="T1,T3,...", help="time these tasks only (default: all)"
    )
    add_episodes_per_task(ap, 100, "episodes per task of the default dataset")
    ap.add_argument("--src", default=None, help="import midas from this src folder (time another commit)")
    ap.add_argument("--no-parts", dest="parts", action="store_false", help="time the loop only")
    ap.add_argument("--cache-gb", type=float, default=0.0, help="time with the sample cache filled (data.cache_gb)")
    ap.add_argument("--compile", action="store_true", help="torch.compile the policy's dense parts (a measurement)")
    ap.add_argument(
        "--policy",
        dest="policy_set",
        action="append",
        type=policy_setting,
        default=[],
        metavar="KEY=VALUE",
        help="a policy config value for every preset, YAML-typed (repeatable), e.g. lm_input_grad=false",
    )
    return ap


def policy_setting(text: str) -> tuple[str, Any]:
    """`key=value` -> (key, the value as YAML reads it), so `false` is a bool and `0.1` a float."""
    import yaml

    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key.strip(), yaml.safe_load(value)


def main() -> None:
    args = parser().parse_args()
    if args.src:
        sys.path.insert(0, os.path.abspath(args.src))
    run(args)


if __name__ == "__main__":
    main()
