"""Keep decoded samples in a few large buffers instead of thousands of small heap blocks.

A trajectory decoded from HDF5 is some twenty numpy arrays of a few bytes to ~200 KB each. Kept for the whole run in
a sample cache, they are allocated from the same malloc heap as every training step's short-lived buffers, between
them, and stay there: the heap becomes a field of long-lived blocks with the step's freed holes between them. An
arena copies a kept sample's arrays, one after another, into chunks of CHUNK_BYTES, each far above glibc's mmap
threshold, so they are mapped outside the heap and the step's allocations are served from a heap that holds nothing
else. The copy is the same sample: same fields, same values, same dtypes and shapes."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TypeVar

import numpy as np

CHUNK_BYTES = 256 * 2**20  # above glibc's largest dynamic mmap threshold (32 MB), so a chunk is never heap memory
ALIGN = 64  # each array starts on a cache line, as numpy's and torch's own allocations do

T = TypeVar("T")


def _walk(value: T, put: Callable[[np.ndarray], np.ndarray]) -> T:
    """`value` rebuilt with `put` applied to every array in it (dataclass fields, dict values, nested)."""
    if isinstance(value, np.ndarray):
        return put(value)  # type: ignore[return-value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        changes = {f.name: _walk(getattr(value, f.name), put) for f in dataclasses.fields(value) if f.init}
        return dataclasses.replace(value, **changes)  # type: ignore[type-var]
    if isinstance(value, dict):
        return {k: _walk(v, put) for k, v in value.items()}  # type: ignore[return-value]
    return value


def _padded(n: int) -> int:
    return -(-n // ALIGN) * ALIGN


def packed_nbytes(value: object) -> int:
    """Arena bytes `value`'s arrays take (each padded to ALIGN): what keeping it costs."""
    total = 0

    def count(a: np.ndarray) -> np.ndarray:
        nonlocal total
        total += _padded(a.nbytes)
        return a

    _walk(value, count)
    return total


class Arena:
    """Append-only storage for the arrays of kept samples, up to `capacity` bytes; `keep` returns the sample with
    its arrays copied in, or None once it would not fit.

    Chunks are allocated as they are needed (numpy's large allocations are mmapped and their pages touched only when
    written), so an arena costs the memory its samples take, not its capacity. Nothing is ever removed: a cache keeps
    its samples for the life of the process."""

    def __init__(self, capacity: int, chunk_bytes: int = CHUNK_BYTES) -> None:
        self.capacity, self.chunk_bytes = capacity, min(chunk_bytes, capacity)
        self.used = 0  # bytes taken by kept arrays, padding included
        self.chunks: list[np.ndarray] = []
        self._tail = 0  # bytes used in the last chunk

    def keep(self, sample: T) -> T | None:
        need = packed_nbytes(sample)
        if self.used + need > self.capacity:
            return None
        if not self.chunks or self._tail + need > self.chunks[-1].nbytes:
            size = max(self.chunk_bytes, need)
            raw = np.empty(size + ALIGN, np.uint8)
            start = -raw.ctypes.data % ALIGN
            self.chunks.append(raw[start : start + size])
            self._tail = 0
        chunk = self.chunks[-1]

        def put(a: np.ndarray) -> np.ndarray:
            start = self._tail
            self._tail += _padded(a.nbytes)
            out = chunk[start : start + a.nbytes].view(a.dtype).reshape(a.shape)
            out[...] = a
            return out

        self.used += need
        return _walk(sample, put)
