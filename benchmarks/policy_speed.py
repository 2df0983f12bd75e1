"""Policy speed on this machine: training throughput (bf16 autocast) against a bf16 matmul peak measured in the
same run, and closed-loop `act()` latency per step with and without the KV cache.

    python benchmarks/policy_speed.py [--presets 2M 4M 20M] [--batch 16] [--threads 2] [--envs 1 4]

`--threads 1` with 4 envs is the setting `midas evaluate` runs a policy in (one thread per worker process, 4
envs per act_batch); 1 env is single-env latency.

Synthetic trajectories (midas.policy.synthetic) stand in for data: 1-3 steps, 2-4 objects, two views,
roughly VIMA-Bench's shape. FLOPs are counted by torch's FlopCounterMode on one real training step (so they
include the frozen MiniLM's forward and its backward to the object tokens), not estimated by formula."""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

import midas.policy.inference as inference
from midas.policy import PRESETS, ActionTokenizer, Policy, PolicyRunner, PromptTokenizer, count_parameters
from midas.policy.collate import collate
from midas.policy.synthetic import SyntheticEpisode, synthetic_sample


def matmul_peak(n: int = 2048, reps: int = 10) -> float:
    """bf16 GEMM TFLOP/s: the ceiling the training numbers are compared with."""
    a, b = torch.randn(n, n, dtype=torch.bfloat16), torch.randn(n, n, dtype=torch.bfloat16)
    a @ b
    start = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2 * n**3 * reps / (time.perf_counter() - start) / 1e12


def train_throughput(policy: Policy, batch, iters: int) -> tuple[float, float]:
    """(trajectories/s, achieved TFLOP/s) of forward + backward + AdamW under bf16 autocast."""
    policy.train()
    opt = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-4)

    def step() -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            loss = policy(batch).loss
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    with FlopCounterMode(display=False) as counter:
        step()
    flops = counter.get_total_flops()
    step()
    times = []
    for _ in range(iters):  # median, not mean: shared machines have bursts of contention
        start = time.perf_counter()
        step()
        times.append(time.perf_counter() - start)
    dt = float(np.median(times))
    return batch.size / dt, flops / dt / 1e12


def act_latency(policy: Policy, use_cache: bool, steps: int, n_envs: int = 1, seed: int = 0) -> list[float]:
    """Seconds per `act_batch()` over `n_envs` envs at steps 1..steps of one episode (median over 5 episodes).
    n_envs = 1 is single-env latency; the evaluator steps 4 envs per worker in one batch."""
    runs = []
    for rep in range(5):
        eps = [SyntheticEpisode(np.random.default_rng(seed + 100 * rep + e), n_objects=4) for e in range(n_envs)]
        observations = [[ep.observation() for ep in eps] for _ in range(steps)]
        runner = PolicyRunner(policy, use_cache=use_cache)
        runner.reset_batch([(ep.prompt, ep.prompt_assets, ep.meta_info) for ep in eps])
        times = []
        for obs in observations:
            start = time.perf_counter()
            runner.act_batch(obs)
            times.append(time.perf_counter() - start)
        runs.append(times)
    return list(np.median(np.array(runs), axis=0))


def _timed(fn: Callable, key: str, spent: dict[str, float]) -> Callable:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        out = fn(*args, **kwargs)
        spent[key] += time.perf_counter() - start
        return out

    return wrapper


def _matmul_chain(policy: Policy, tokens: int, reps: int = 30) -> float:
    """Median seconds of the decoder's matmuls alone for one call on `tokens` new tokens, back to back in layer
    order (so the weights stream as in a real call)."""
    weights = [
        m.weight
        for block in policy.decoder.blocks
        for m in (block.attn.q, block.attn.kv, block.attn.proj, block.mlp.up, block.mlp.down)
    ]
    inputs = [torch.randn(tokens, w.shape[1]) for w in weights]
    times = []
    with torch.inference_mode():
        for rep in range(reps + 3):
            start = time.perf_counter()
            for x, w in zip(inputs, weights):
                torch.nn.functional.linear(x, w)
            if rep >= 3:
                times.append(time.perf_counter() - start)
    return float(np.median(times))


def cached_act_breakdown(policy: Policy, step: int = 5, reps: int = 20) -> dict[str, float]:
    """Median seconds of one cached single-env act() at `step`, split into the object crops, the object encoder,
    the decoder calls and the rest (heads, sampling, decoding to the env's action), plus the decoder calls'
    floor: their matmuls alone at the same token counts (the observation chunk, then one token per remaining
    action dimension). Every call must stream all decoder weights, so no cached implementation beats that floor
    on this CPU, whatever its per-op overhead."""
    extract = inference.extract_objects
    samples: dict[str, list[float]] = defaultdict(list)
    chunk_sizes: list[int] = []
    for rep in range(reps):
        ep = SyntheticEpisode(np.random.default_rng(rep), n_objects=4)
        runner = PolicyRunner(policy, use_cache=True)
        runner.reset(ep.prompt, ep.prompt_assets, ep.meta_info)
        for _ in range(step - 1):
            runner.act(ep.observation())
        obs = ep.observation()
        spent: dict[str, float] = defaultdict(float)
        decoder_forward = _timed(policy.decoder.forward, "decoder calls", spent)
        chunk_sizes = []

        def counted_forward(
            x: torch.Tensor, *args: Any, forward: Callable = decoder_forward, chunk_sizes: list = chunk_sizes
        ) -> torch.Tensor:
            chunk_sizes.append(x.shape[1])
            return forward(x, *args)

        policy.decoder.forward = counted_forward  # type: ignore[method-assign]
        inference.extract_objects = _timed(extract, "object crops", spent)
        policy.embed_observations = _timed(policy.embed_observations, "object encoder", spent)
        try:
            start = time.perf_counter()
            runner.act(obs)
            spent["act"] = time.perf_counter() - start
        finally:
            inference.extract_objects = extract
            del policy.embed_observations, policy.decoder.forward
        for key, value in spent.items():
            samples[key].append(value)
    out = {key: float(np.median(values)) for key, values in samples.items()}
    out["rest"] = out["act"] - out["object crops"] - out["object encoder"] - out["decoder calls"]  # of the medians
    out["decoder matmul floor"] = sum(_matmul_chain(policy, n) for n in chunk_sizes)
    return out


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["2M", "4M", "20M"])
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--iters", type=int, default=10)
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--envs",
        type=int,
        nargs="+",
        default=[1, 4],
        help="act() batch sizes to time (1 = single-env latency; the evaluator batches 4)",
    )
    return ap


def main() -> None:
    args = parser().parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    peak = max(matmul_peak() for _ in range(3))
    print(f"threads={args.threads}  bf16 matmul peak (2048^3 GEMM): {peak:.2f} TFLOP/s")
    rng = np.random.default_rng(0)
    samples = [synthetic_sample(rng) for _ in range(args.batch)]
    print(
        f"{'preset':>6} {'params w/o LM':>13} {'traj/s':>8} {'TFLOP/s':>8} {'% peak':>7}   act() ms at step "
        f"1..{args.steps} (cache / no cache), speed-up at step 5"
    )
    for label in args.presets:
        policy = Policy(PRESETS[label])
        batch = collate(samples, ActionTokenizer(), PromptTokenizer.from_config(policy.config))
        traj_s, tflops = train_throughput(policy, batch, args.iters)
        policy.eval()
        print(
            f"{label:>6} {count_parameters(policy) / 1e6:>12.2f}M {traj_s:>8.1f} {tflops:>8.3f} "
            f"{100 * tflops / peak:>6.1f}%"
        )
        for n_envs in args.envs:
            cached = act_latency(policy, True, args.steps, n_envs)
            uncached = act_latency(policy, False, args.steps, n_envs)
            print(f"{'':>40} {n_envs} env(s) cache    " + " ".join(f"{1e3 * t:6.1f}" for t in cached))
            print(f"{'':>40} {n_envs} env(s) no cache " + " ".join(f"{1e3 * t:6.1f}" for t in uncached))
            print(f"{'':>40} {n_envs} env(s) step-5 speed-up {uncached[4] / cached[4]:.1f}x", flush=True)
            if n_envs == 1 and args.steps >= 5:
                parts = cached_act_breakdown(policy)
                floor = parts["act"] - parts["decoder calls"] + parts["decoder matmul floor"]
                print(
                    f"{'':>40} 1 env cached act at step 5, ms: "
                    + ", ".join(f"{k} {1e3 * v:.2f}" for k, v in parts.items())
                )
                print(
                    f"{'':>40} 1 env with the decoder calls at their matmul floor: {1e3 * floor:.2f} ms, "
                    f"step-5 speed-up at most {uncached[4] / floor:.1f}x",
                    flush=True,
                )


if __name__ == "__main__":
    main()
