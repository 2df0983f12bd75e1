"""The importer's unpickler refuses, in bounded time and memory, pickles made to exhaust them (issue 40)."""

from __future__ import annotations

import pickle
import resource
import time

import numpy as np
import pytest

from midas.data import safe_pickle as sp


def _shared(depth: int) -> bytes:
    """A list holding one list twice, `depth` levels deep: 2 * depth objects, 2**depth leaves."""
    x: list = [1]
    for _ in range(depth):
        x = [x, x]
    return pickle.dumps(x, protocol=4)


@pytest.mark.parametrize("depth", [22, 40])
def test_memo_fan_out_is_refused_at_once(depth):
    data = _shared(depth)
    assert len(data) < 300
    t0 = time.perf_counter()
    with pytest.raises(sp.LimitError, match="nodes once shared references are expanded"):
        sp.loads(data)
    assert time.perf_counter() - t0 < 5


@pytest.mark.parametrize(
    "data, what",
    [
        (b"\x80\x02cbuiltins\nbytearray\nJ\x00\x00\x00\x80\x85R.", "negative"),  # 2**31 as a signed int
        (b"\x80\x02cbuiltins\nbytearray\nJ\x00\x00\x00\x7f\x85R.", "bytearray would allocate 2,130,706,432 bytes"),
        (b"\x80\x02cnumpy\nndarray\nJ\x00\x00\x00\x7f\x85R.", "numpy.ndarray would allocate"),
        (
            b"\x80\x02cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\nJ\x00\x00\x00\x7f\x85C\x01b\x87R.",
            "numpy array reconstruction would allocate",
        ),
    ],
)
def test_size_arguments_cannot_allocate_gigabytes(data, what):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(pickle.UnpicklingError, match=what):
        sp.loads(data)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 100 * 1024  # KiB: under 100 MB more


def test_too_many_objects_and_too_large_containers_are_refused(monkeypatch):
    monkeypatch.setattr(sp, "MAX_CONTAINER", 1000)
    with pytest.raises(sp.LimitError, match="a list of 1,001 items, past the 1,000 limit"):
        sp.loads(pickle.dumps(list(range(1001))))
    monkeypatch.setattr(sp, "MAX_OBJECTS", 100)
    with pytest.raises(sp.LimitError, match="more than 100 objects"):
        sp.loads(pickle.dumps([[i] for i in range(200)]))
    monkeypatch.setattr(sp, "MAX_PICKLE_BYTES", 10)
    with pytest.raises(sp.LimitError, match="exceeds the 10-byte limit"):
        sp.loads(pickle.dumps(list(range(20))))


def test_ordinary_data_and_cycles_still_load():
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    cyclic: list = [1]
    cyclic.append(cyclic)
    out = sp.loads(pickle.dumps({"a": a, "b": bytearray(b"xyz"), "c": cyclic, "shared": [[a, a]] * 3}))
    assert np.array_equal(out["a"], a) and out["b"] == bytearray(b"xyz") and out["c"][1] is out["c"]
