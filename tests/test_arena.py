"""The sample arena: a kept sample is the same sample, its arrays copied into the arena's chunks."""

import dataclasses

import numpy as np

from midas.data.arena import ALIGN, Arena, packed_nbytes
from midas.data.objects import ObjectView
from midas.data.reader import FramedSample
from midas.data.sample import PromptAssetObjects


def _sample(seed: int, steps: int = 3, objects: int = 4) -> FramedSample:
    rng = np.random.default_rng(seed)
    view = lambda n: ObjectView(  # noqa: E731
        rng.integers(0, 255, (n, 2, 3, 32, 32), dtype=np.uint8),
        rng.random((n, 2, 4), dtype=np.float32),
        rng.random((n, 2)) > 0.5,
    )
    crops = rng.integers(0, 255, (steps + 1, objects, 2, 3, 32, 32), dtype=np.uint8)
    return FramedSample(
        task="twist",
        prompt="turn {dragged_obj}",
        prompt_assets={
            "dragged_obj": PromptAssetObjects(
                "object", view(1), "the red letter V", np.array([2]), np.ones((1, 8), bool)
            )
        },
        obs_crops=crops[:, :, ::-1],  # a non-contiguous array is copied as its values
        obs_bboxes=rng.random((steps + 1, objects, 2, 4), dtype=np.float32),
        obs_mask=rng.random((steps + 1, objects, 2)) > 0.5,
        ee=1,
        actions={"pose0_position": rng.random((steps, 2), dtype=np.float32)},
        seed=seed,
        rgb={"front": rng.integers(0, 255, (steps + 1, 3, 8, 16), dtype=np.uint8)},
    )


def _arrays(value: object) -> list[np.ndarray]:
    if isinstance(value, np.ndarray):
        return [value]
    if dataclasses.is_dataclass(value):
        return [a for f in dataclasses.fields(value) for a in _arrays(getattr(value, f.name))]
    if isinstance(value, dict):
        return [a for v in value.values() for a in _arrays(v)]
    return []


def test_a_kept_sample_is_the_same_sample_with_its_arrays_in_the_arena():
    arena = Arena(capacity=2**24, chunk_bytes=2**20)
    original = _sample(0)
    kept = arena.keep(original)
    assert type(kept) is FramedSample and kept.task == original.task and kept.ee == 1 and kept.seed == 0
    assert kept.prompt_assets["dragged_obj"].description == "the red letter V"
    old, new = _arrays(original), _arrays(kept)
    assert len(new) == len(old) == 12  # 3 observation, 3 action, 5 prompt, 1 frame arrays
    for a, b in zip(old, new, strict=True):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
        assert not np.shares_memory(a, b) and np.shares_memory(b, arena.chunks[0])
        assert b.__array_interface__["data"][0] % ALIGN == 0
    assert arena.used == packed_nbytes(original) >= sum(a.nbytes for a in old)


def test_the_arena_keeps_what_fits_and_opens_chunks_as_it_fills():
    one = packed_nbytes(_sample(0))
    arena = Arena(capacity=int(3.5 * one), chunk_bytes=int(1.5 * one))
    kept = [arena.keep(_sample(i)) for i in range(5)]
    assert [k is not None for k in kept] == [True, True, True, False, False]
    assert len(arena.chunks) == 3 and arena.used == 3 * one  # one sample per chunk: a second does not fit in 1.5
    assert all(np.array_equal(k.obs_crops, _sample(i).obs_crops) for i, k in enumerate(kept[:3]))
    small = Arena(capacity=10 * one, chunk_bytes=one // 2)  # a sample larger than a chunk gets a chunk of its size
    assert small.keep(_sample(0)) is not None and small.chunks[0].nbytes == one
