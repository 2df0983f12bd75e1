"""Issue 20 on the data side: every fault gives one clear line and a way back (repair, resume), never a silent
wrong result. Damaged folders are built on the fly from tiny fake-env datasets."""

from __future__ import annotations

import errno
import fcntl
import os
import shutil
import signal

import h5py
import pytest
from test_data_helpers import FakeEnv

from midas.cli import main
from midas.contract import SCENE_VERSION
from midas.data.generate import generate
from midas.data.manifest import read_manifest, write_manifest
from midas.data.parallel import open_output
from midas.data.reader import TrajectoryDataset
from midas.data.validate import validate_dataset
from midas.data.writer import sha256_file
from midas.errors import EnvironmentFault

FAKE = "test_data_helpers:make_fake_env"
ARGS = dict(tasks=["rotate", "rearrange"], episodes_per_task=10, shard_size=3, chunk_episodes=5, env_factory=FAKE)
SAMPLE = "/work/shared/vima-data-sample"


def make_faulty_env(task: str, partition: str = "train") -> FakeEnv:
    """The fake env, in a worker that dies by SIGKILL at seed FAULT_KILL_AT_SEED or whose disk fills up once
    FAULT_DISK_FULL_AFTER episodes were stored (both read in the spawned worker, from its environment)."""
    kill_at = int(os.environ.get("FAULT_KILL_AT_SEED", "-1"))
    full_after = int(os.environ.get("FAULT_DISK_FULL_AFTER", "-1"))
    env = FakeEnv(task, partition)
    if kill_at >= 0:
        reset = env.reset

        def dying_reset(seed: int) -> tuple[dict, dict]:
            if seed == kill_at:
                os.kill(os.getpid(), signal.SIGKILL)
            return reset(seed)

        env.reset = dying_reset  # type: ignore[method-assign]
    if full_after >= 0:
        from midas.data import writer

        add, stored = writer.ShardWriter.add, []

        def full_add(self: writer.ShardWriter, ep):  # type: ignore[no-untyped-def]
            if len(stored) >= full_after:
                raise OSError(errno.ENOSPC, "No space left on device", self.tmp_path)
            stored.append(ep.seed)
            return add(self, ep)

        writer.ShardWriter.add = full_add  # type: ignore[method-assign]
    return env


def _episodes(root: str) -> dict[tuple[str, int], tuple]:
    """(task, seed) -> what training reads of it: prompt, actions, object crops."""
    ds = TrajectoryDataset(root)
    out = {}
    for i in range(len(ds)):
        s = ds[i]
        out[(s.task, s.seed)] = (s.prompt, {k: v.tolist() for k, v in s.actions.items()}, s.obs_crops.tobytes())
    ds.close()
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> str:
    root = str(tmp_path_factory.mktemp("faults") / "ref")
    generate(root, workers=1, **ARGS)
    return root


def _copy(src: str, dst) -> str:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns(".*lock"))
    return str(dst)


def _err(capsys: pytest.CaptureFixture) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


def test_generate_names_and_repairs_missing_and_truncated_shards(reference, tmp_path):
    root = _copy(reference, tmp_path / "d")
    shards = [s.name for s in read_manifest(root).shards]
    os.remove(os.path.join(root, shards[1]))
    path = os.path.join(root, shards[3])
    os.truncate(path, os.path.getsize(path) // 2)
    assert validate_dataset(root, checksums=False)  # damaged and seen
    report = generate(root, workers=2, **ARGS)
    assert [r.split(" is ")[0] for r in report.repaired] == [f"shard {shards[1]}", f"shard {shards[3]}"]
    assert "missing" in report.repaired[0] and "truncated" in report.repaired[1] and "repaired: shard" in str(report)
    assert report.generated == 6 and not report.shortfalls
    assert validate_dataset(root) == [] and read_manifest(root).lost == {}
    assert _episodes(root) == _episodes(reference)  # the same seeds, so the same episodes as never damaged


def test_a_repair_interrupted_after_dropping_the_shard_still_restores_its_seeds(reference, tmp_path):
    root = _copy(reference, tmp_path / "d")
    os.remove(os.path.join(root, read_manifest(root).shards[0].name))
    open_output(root, read_manifest(root).origin, lambda old, new: None).close()  # dropped, then the run died
    assert read_manifest(root).lost  # ... but the manifest remembers which seeds to make again
    generate(root, workers=1, **ARGS)
    assert _episodes(root) == _episodes(reference)


def test_opening_a_damaged_dataset_for_training_fails_at_once(reference, tmp_path):
    root = _copy(reference, tmp_path / "d")
    name = read_manifest(root).shards[2].name
    os.remove(os.path.join(root, name))
    with pytest.raises(Exception, match=f"shard {name} is missing; rerun the `midas data generate`"):
        TrajectoryDataset(root)


def _flip(path: str, offset: int) -> None:
    with open(path, "r+b") as fh:
        fh.seek(offset)
        byte = fh.read(1)
        fh.seek(offset)
        fh.write(bytes([byte[0] ^ 0x01]))


def test_a_flipped_byte_in_a_prompt_attribute_is_caught_by_the_checksum(reference, tmp_path, capsys):
    root = _copy(reference, tmp_path / "d")
    shard = read_manifest(root).shards[0]
    path = os.path.join(root, shard.name)
    with h5py.File(path) as f:
        prompt = f["traj_000000"].attrs["prompt"].encode()
    data = open(path, "rb").read()
    _flip(path, data.index(prompt) + 1)  # "Rearrange" -> "Searrange": an attribute, no fletcher32 on it
    assert validate_dataset(root, checksums=False) == []  # the cheap checks cannot see it (docs/data.md says so)
    assert main(["data", "validate", root]) == 1
    out = capsys.readouterr().out
    assert f"shard {shard.name}: sha256 does not match the manifest (corrupted); delete the shard, then rerun" in out
    os.remove(path)  # the way back the message gives
    generate(root, workers=1, **ARGS)
    assert _episodes(root) == _episodes(reference)


def test_deep_validation_decodes_every_chunk(reference, tmp_path, capsys):
    """A shard whose manifest sha256 was taken after the damage (e.g. adopted by resume) passes the sha256
    check; --deep still finds the bad chunk through fletcher32."""
    root = _copy(reference, tmp_path / "d")
    manifest = read_manifest(root)
    shard = manifest.shards[1]
    path = os.path.join(root, shard.name)
    with h5py.File(path) as f:
        offset = f["traj_000001/obs/objects/crops"].id.get_chunk_info(0).byte_offset
    _flip(path, offset + 20)
    shard.sha256 = sha256_file(path)
    write_manifest(root, manifest)
    assert main(["data", "validate", root]) == 0
    capsys.readouterr()
    assert main(["data", "validate", root, "--deep"]) == 1
    out = capsys.readouterr().out
    assert f"shard {shard.name}: traj_000001: dataset obs/objects/crops does not decode" in out and "INVALID" in out


def test_another_run_holding_the_lock_is_one_line_exit_5(tmp_path, capsys):
    root = tmp_path / "d"
    root.mkdir()
    fd = os.open(root / ".lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        assert main(["data", "generate", "--out", str(root), "--tasks", "T1", "--episodes-per-task", "1"]) == 5
    finally:
        os.close(fd)
    err = _err(capsys)
    assert "is being written by another run" in err and f"{root}/.lock" in err
    assert not (root / "manifest.json").exists()


def test_a_killed_worker_is_one_fault_and_a_rerun_resumes(reference, tmp_path, monkeypatch):
    root = str(tmp_path / "d")
    monkeypatch.setenv("FAULT_KILL_AT_SEED", "24")  # worker 1 dies after its first shard (seeds 20-22)
    with pytest.raises(EnvironmentFault, match=r"worker 1: process \d+ killed by SIGKILL without reporting.*rerun"):
        generate(root, workers=2, **dict(ARGS, env_factory="test_data_faults:make_faulty_env"))
    kept = read_manifest(root).total
    assert 3 <= kept < 20  # the finished shards are kept
    monkeypatch.delenv("FAULT_KILL_AT_SEED")
    report = generate(root, workers=2, **ARGS)
    assert report.already_present == kept and report.generated == 20 - kept
    assert _episodes(root) == _episodes(reference)


def test_disk_full_in_a_worker_is_one_fault_and_a_rerun_resumes(reference, tmp_path, monkeypatch):
    root = str(tmp_path / "d")
    monkeypatch.setenv("FAULT_DISK_FULL_AFTER", "4")
    with pytest.raises(EnvironmentFault, match=r"worker 0: disk full writing .*shard-000-00001\.h5\.tmp.*rerun"):
        generate(root, workers=1, **dict(ARGS, env_factory="test_data_faults:make_faulty_env"))
    assert read_manifest(root).total == 3 and not [n for n in os.listdir(root) if n.endswith(".tmp")]
    monkeypatch.delenv("FAULT_DISK_FULL_AFTER")
    generate(root, workers=1, **ARGS)
    assert _episodes(root) == _episodes(reference)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--shard-size", "0"], "shard_size must be >= 1, got 0"),
        (["--shard-size", "-3"], "shard_size must be >= 1, got -3"),
        (["--episodes-per-task", "0"], "episodes_per_task must be >= 1, got 0"),
        (["--tasks", "no_such_task"], "no_such_task"),
        (["--seed", "9999999"], "outside"),
        (["--partition", "L4"], "visual_manipulation is not in partition L4"),
        (["--episodes-per-task", str(10**12)], "outside"),
    ],
)
def test_generate_refuses_nonsense_before_making_a_folder(tmp_path, capsys, argv, message):
    out = tmp_path / "d"
    assert main(["data", "generate", "--out", str(out), "--tasks", "T1", *argv]) == 2
    assert message in _err(capsys) and not out.exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--episodes-per-task", "0"], "--episodes-per-task must be >= 1, got 0"),
        (["--episodes-per-task", "-2"], "--episodes-per-task must be >= 1, got -2"),
        (["--tasks", "no_such_task"], "no_such_task"),
    ],
)
def test_bench_run_refuses_nonsense_before_any_episode(tmp_path, capsys, argv, message):
    out = tmp_path / "r"
    assert main(["bench", "run", "--tasks", "T1", "--out", str(out), *argv]) == 2
    assert message in _err(capsys) and not out.exists()


def test_a_no_op_rerun_with_other_tasks_keeps_the_origin(reference, tmp_path):
    root = _copy(reference, tmp_path / "d")
    before = read_manifest(root).origin
    report = generate(root, workers=1, **dict(ARGS, tasks=["rotate"], episodes_per_task=4))
    assert report.generated == 0 and read_manifest(root).origin == before
    with pytest.raises(ValueError, match="cannot resume: origin seed_base is 0 in the folder, 7 now"):
        generate(root, workers=1, seed_offset=7, **ARGS)


def test_a_folder_of_other_scenes_is_never_extended(reference, tmp_path):
    """Data drawn by an older revision of the scenes (SCENE_VERSION) must not be topped up with new episodes: the
    mix would train on two benchmarks. A folder from before the origin recorded it reads as None."""
    root = _copy(reference, tmp_path / "d")
    manifest = read_manifest(root)
    assert manifest.origin["scene_version"] == SCENE_VERSION
    manifest.origin.pop("scene_version")
    write_manifest(root, manifest)
    with pytest.raises(ValueError, match=f"origin scene_version is None in the folder, {SCENE_VERSION} now"):
        generate(root, workers=1, **dict(ARGS, episodes_per_task=12))


def test_import_vima_fails_with_a_summary_when_anything_is_skipped(tmp_path, capsys, monkeypatch):
    src, out = tmp_path / "src", tmp_path / "out"
    for name in ("000000", "000001", "copy-of-000000"):
        shutil.copytree(os.path.join(SAMPLE, "rotate", "000000"), src / "rotate" / name)
    obs = src / "rotate" / "000001" / "obs.pkl"  # a blocked call with one argument inside the metadata: refused,
    obs.write_bytes(b"(dS'extra'\ncposix\nsystem\n(S'true'\ntRs.")  # not read back as the string 'true'
    monkeypatch.setenv("TQDM_DISABLE", "1")  # what --quiet sets, restored afterwards (this process's tqdm bars
    assert main(["data", "import-vima", str(src), "--out", str(out), "--quiet"]) == 1  # still draw: read at import)
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()[-1]
    assert captured.err.count("error:") == 1 and "Traceback" not in captured.err
    assert err.startswith("midas data import-vima: error: 2 trajectories or folders skipped (reasons listed above)")
    assert "the 1 imported are kept" in err
    assert "skipped rotate/000001: obs.pkl refused: blocked callable posix.system" in captured.out
    assert "skipped rotate/copy-of-000000: not a trajectory folder" in captured.out
    assert len(TrajectoryDataset(out)) == 1
