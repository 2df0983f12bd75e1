"""The training process's heap: give the memory a step freed back to the operating system, or run on jemalloc.

A step's tensors change size from batch to batch (prompts, histories and object counts vary by task), and glibc's
malloc serves the 128 KB-1 MB ones from its heap once its dynamic mmap threshold has risen past them; the holes
they leave when freed are reused only in part, so the process grows with every step. Measured on the full-suite
data (docs/training.md "Memory over a full-suite run"): 11 MB a step, 1.7 to 6.1 GB resident over 380 fine-tuning
steps; with `malloc_trim(0)` every 50 steps 2.4 GB after 300 steps (most of it the sample cache filling), at the
same step rate. A fixed 128 KB mmap threshold (MALLOC_MMAP_THRESHOLD_) held the growth as well but cost ~30% of the
step rate; a 1 MB one did not hold it. Training itself is unchanged: this only returns pages nothing uses.

The trims hold the size, not the speed: over a full-suite stage glibc's allocator itself grows slower as the sample
cache fills (its share of the trainer's CPU rose from 4% to 18% in 17 minutes). `allocator: jemalloc` runs the
process on jemalloc instead, which a process can only get at its start (LD_PRELOAD), so the CLI restarts itself
once with it (`exec_with_allocator`); where the library is missing it says so and goes on with the system heap.
Measured in docs/training.md ("Memory over a full-suite run")."""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os
import sys

JEMALLOC = "jemalloc"
# Set in the restarted process: a preload the loader ignored must not restart it again.
RESTARTED_ENV = "MIDAS_ALLOCATOR_RESTARTED"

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


def find_jemalloc() -> str | None:
    """The jemalloc shared library the dynamic loader would find (`libjemalloc.so.2` from Debian's libjemalloc2,
    say), or None."""
    return ctypes.util.find_library(JEMALLOC)


def allocator_in_use() -> str:
    """ "jemalloc" when this process has jemalloc mapped (Linux's /proc/self/maps), else "system"."""
    try:
        with open("/proc/self/maps") as maps:
            return JEMALLOC if any("libjemalloc" in line for line in maps) else "system"
    except OSError:
        return "system"


def exec_with_allocator(allocator: str, argv: list[str] | None = None) -> None:
    """Make the process run on `allocator`: for "jemalloc" not yet in use, replace this process by the same
    command (`argv`, default the interpreter's own command line) with jemalloc preloaded. Returns (with a line on
    stderr) when the library is not installed or a restart did not load it; does nothing for "system". Call it
    before any work starts: what the process did before the restart is not kept."""
    if allocator != JEMALLOC or allocator_in_use() == JEMALLOC:
        return
    library = find_jemalloc()
    if library is None or os.environ.get(RESTARTED_ENV):
        why = "not found (Debian/Ubuntu: apt-get install libjemalloc2)" if library is None else "did not load"
        print(f"allocator: jemalloc {why}; running on the system allocator", file=sys.stderr)
        return
    env = dict(os.environ, **{RESTARTED_ENV: "1"})
    env["LD_PRELOAD"] = ":".join(p for p in (library, os.environ.get("LD_PRELOAD", "")) if p)
    command = argv if argv is not None else [sys.executable, *sys.orig_argv[1:]]
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(command[0], command, env)
