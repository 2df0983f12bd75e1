"""Give the memory a training step freed back to the operating system.

A step's tensors change size from batch to batch (prompts, histories and object counts vary by task), and glibc's
malloc serves the 128 KB-1 MB ones from its heap once its dynamic mmap threshold has risen past them; the holes
they leave when freed are reused only in part, so the process grows with every step. Measured on the full-suite
data (docs/training.md "Memory over a full-suite run"): 11 MB a step, 1.7 to 6.1 GB resident over 380 fine-tuning
steps; with `malloc_trim(0)` every 50 steps 2.4 GB after 300 steps (most of it the sample cache filling), at the
same step rate. A fixed 128 KB mmap threshold (MALLOC_MMAP_THRESHOLD_) held the growth as well but cost ~30% of the
step rate; a 1 MB one did not hold it. Training itself is unchanged: this only returns pages nothing uses."""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

TRIM_EVERY = 50  # optimizer steps between two trims: a trim takes milliseconds, 50 steps grow ~0.5 GB untrimmed


@functools.cache
def _malloc_trim() -> object | None:
    """glibc's `malloc_trim`, or None where the C library has none (macOS, musl, Windows)."""
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        return getattr(ctypes.CDLL(name), "malloc_trim", None)
    except OSError:
        return None


def release_freed_memory() -> bool:
    """Return the heap's free pages to the OS; False where the allocator offers no way to."""
    trim = _malloc_trim()
    if trim is None:
        return False
    trim(0)  # type: ignore[operator]
    return True
