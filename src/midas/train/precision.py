"""Which floating-point precision a run trains in: `precision: auto` picks bf16 only where bf16 is fast.

Why measure instead of assuming: bf16 autocast helps on GPUs and on CPUs with native bf16 matmuls (Intel AMX,
AVX512-BF16; 1.3x for a 20M step on the project's AMX machine), but a CPU without them (e.g. an AVX2-only AMD
EPYC) emulates every bf16 matmul: on such a 2-core VM a 320x384 @ 384x1536 product took 283 ms in bf16 against
2.6 ms in fp32, and the same 2M config trained 25x slower (1.6 vs 40 trajectories/s; benchmarks/train_speed.py,
docs/training.md). The CPU capability string does not tell the two apart reliably, so `auto` times one small
matmul in each precision, once per process, and keeps bf16 only if it is faster. The choice never changes what
is learned beyond rounding; it is printed at start."""

from __future__ import annotations

import contextlib
import functools
import time

import torch

from midas.train.config import PRECISIONS

PROBE_SIZE = 256  # big enough to reach a kernel's steady state, small enough that emulated bf16 takes ~0.1 s


def _matmul_seconds(dtype: torch.dtype, n: int = PROBE_SIZE, repeats: int = 3) -> float:
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    a @ b  # first call pays kernel selection
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return best


@functools.cache
def cpu_bf16_speedup() -> float:
    """fp32 matmul time / bf16 matmul time on this CPU (> 1: bf16 is faster). Measured once per process."""
    return _matmul_seconds(torch.float32) / _matmul_seconds(torch.bfloat16)


def resolve_precision(requested: str, device: torch.device) -> str:
    """ "bf16" or "fp32" for `requested` in PRECISIONS on `device`. An explicit choice is kept as asked (a GPU
    without bf16 is refused, since there bf16 cannot run at all)."""
    if requested not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {requested!r}")
    if device.type == "cuda":
        if requested == "auto":
            return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
        if requested == "bf16" and not torch.cuda.is_bf16_supported():
            raise ValueError("precision='bf16' but this GPU has no bf16 support; use precision=fp32 or auto")
        return requested
    if requested == "auto":
        return "bf16" if cpu_bf16_speedup() > 1.0 else "fp32"
    return requested


def autocast(precision: str, device: torch.device) -> contextlib.AbstractContextManager:
    """The autocast context of a resolved precision ("bf16" or "fp32")."""
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16)


def describe(requested: str, resolved: str, device: torch.device) -> str:
    """One line for the run's log: what was asked, what runs, and on a CPU why."""
    if device.type != "cpu":
        return f"precision {resolved}" + (" (auto)" if requested == "auto" else "")
    ratio = cpu_bf16_speedup()
    why = f"bf16 matmul {ratio:.2f}x the speed of fp32 on this CPU"
    if requested == "auto":
        return f"precision {resolved} (auto: {why})"
    if resolved == "bf16" and ratio < 1.0:
        return f"precision bf16 as asked, although {why}; precision=auto would pick fp32"
    return f"precision {resolved}"
