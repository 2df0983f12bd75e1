"""Generation with a fake env: determinism of the seed set, and resume after SIGKILL at an arbitrary moment."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from midas.contract import EVAL_SEED_BASE
from midas.data.generate import generate, plan_units
from midas.data.manifest import read_manifest
from midas.data.validate import validate_dataset

FAKE = "test_data_helpers:make_fake_env"
TESTS = os.path.dirname(os.path.abspath(__file__))
ARGS = dict(tasks=["rotate", "rearrange"], episodes_per_task=30, shard_size=4, chunk_episodes=10, env_factory=FAKE)


def _seeds(root) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    for s in read_manifest(root).shards:
        for t in s.trajectories:
            out.setdefault(t.task, []).append(t.seed)
    return {k: sorted(v) for k, v in out.items()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("gen") / "ref")
    report = generate(root, workers=2, **ARGS)
    return root, report


def test_uninterrupted_run(reference):
    root, report = reference
    seeds = _seeds(root)
    assert {k: len(v) for k, v in seeds.items()} == {"rotate": 30, "rearrange": 30}
    for v in seeds.values():
        assert len(set(v)) == len(v)
        assert not any(s % 7 == 3 or s % 11 == 5 for s in v)  # failed and raising seeds are never kept
        assert v[:5] == [0, 1, 2, 4, 6]  # seed = base + i, bumped past failures
    assert report.generated == 60 and report.failed_attempts > 0 and not report.shortfalls
    assert validate_dataset(root) == []
    again = generate(root, workers=2, **ARGS)  # complete: nothing to do
    assert again.generated == 0 and again.already_present == 60


def test_seed_set_independent_of_worker_count(reference, tmp_path):
    generate(str(tmp_path / "w3"), workers=3, **ARGS)
    assert _seeds(str(tmp_path / "w3")) == _seeds(reference[0])


def test_resume_after_sigkill_matches_uninterrupted(reference, tmp_path):
    root = str(tmp_path / "killed")
    code = (
        f"import sys; sys.path.insert(0, {TESTS!r}); from midas.data.generate import generate; "
        f"generate({root!r}, workers=2, **{ARGS!r})"
    )
    env = dict(os.environ, FAKE_ENV_DELAY="0.03")
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # kill once some shards are listed and more are being written
        try:
            total = json.load(open(os.path.join(root, "manifest.json")))["total"]
        except (OSError, ValueError):
            total = 0
        if total >= 8:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)  # the parent only: its workers are orphaned mid-episode
    proc.wait()
    killed_total = read_manifest(root).total
    assert 8 <= killed_total < 60
    report = generate(root, workers=2, **ARGS)
    assert report.already_present >= killed_total and report.generated == 60 - report.already_present
    assert _seeds(root) == _seeds(reference[0])
    assert not [n for n in os.listdir(root) if n.endswith(".tmp")]
    assert validate_dataset(root) == []


def test_refuses_eval_seeds_and_changed_origin(reference, tmp_path):
    with pytest.raises(ValueError, match="outside"):
        plan_units(["rotate"], 10, EVAL_SEED_BASE - 5, {}, 10)
    with pytest.raises(Exception, match="cannot resume: origin seed_base"):
        generate(reference[0], workers=1, seed_offset=1000, **ARGS)
    units = plan_units(["rotate"], 25, 0, {"rotate": [0, 1, 2, 41, 42]}, 10)
    assert [(u.chunk, u.target, u.done, u.next_seed) for u in units] == [(0, 10, 3, 3), (1, 10, 2, 43), (2, 5, 0, 80)]


def _real_env_available() -> bool:
    try:
        import midas.bench.env  # noqa: F401
    except Exception:
        return False
    return True


REAL = dict(tasks=["rotate", "visual_manipulation"], episodes_per_task=3, shard_size=2, chunk_episodes=2)


@pytest.mark.skipif(not _real_env_available(), reason="midas.bench.env not importable")
def test_real_env_generation(tmp_path):
    import numpy as np

    from midas.data.objects import extract_objects
    from midas.data.reader import TrajectoryDataset

    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    report = generate(a, workers=2, **REAL)
    assert report.generated == 6 and validate_dataset(a) == []
    generate(b, workers=1, **REAL)
    assert _seeds(a) == _seeds(b)  # the simulator is deterministic per seed, so the seed set is too
    ds = TrajectoryDataset(a, load_frames=True)
    for i in range(len(ds)):
        s = ds[i]
        assert s.task in REAL["tasks"] and s.prompt and s.prompt_assets
        import h5py

        e = ds.entries[i]
        with h5py.File(os.path.join(a, e.shard)) as f:
            ids = f[f"{e.record.group}/obs/objects/obj_ids"][()].tolist()
        for t in range(s.n_steps + 1):
            ref = extract_objects({v: s.rgb[v][t] for v in s.rgb}, {v: s.segm[v][t] for v in s.segm}, ids)
            np.testing.assert_array_equal(s.obs_crops[t], ref.crops)
        assert s.obs_mask[0].any()


@pytest.mark.slow
@pytest.mark.skipif(not _real_env_available(), reason="midas.bench.env not importable")
def test_real_env_resume_after_sigkill(tmp_path):
    args = dict(tasks=["rearrange", "rotate"], episodes_per_task=20, shard_size=2, chunk_episodes=5)
    ref, root = str(tmp_path / "ref"), str(tmp_path / "killed")
    generate(ref, workers=2, **args)
    code = f"from midas.data.generate import generate; generate({root!r}, workers=2, **{args!r})"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if json.load(open(os.path.join(root, "manifest.json")))["total"] >= 6:
                break
        except (OSError, ValueError):
            pass
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    generate(root, workers=2, **args)
    assert _seeds(root) == _seeds(ref)
    assert validate_dataset(root) == []
