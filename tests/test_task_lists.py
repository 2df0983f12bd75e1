"""Task lists: bad names fail before anything is written, aliases become canonical names in the data, `all`
means the partition's tasks, `exclude_tasks` works with aliases, and an import that finds nothing is refused."""

from __future__ import annotations

import os

import pytest
from test_train_helpers import write_tiny_dataset

from midas.bench.partitions import LEVEL_TASKS
from midas.data.generate import generate, resolve_tasks
from midas.data.manifest import read_manifest
from midas.data.vima_import import import_vima
from midas.train.config import DataConfig, TrainConfig
from midas.train.dataset import check_dataset

FAKE = "test_data_helpers:make_fake_env"


def test_all_means_the_partitions_tasks():
    assert resolve_tasks("train", ["all"]) == ("train", list(LEVEL_TASKS["train"]))
    assert len(resolve_tasks("train", None)[1]) == 13
    assert resolve_tasks("novel_task_generalization", ["ALL"]) == ("L4", list(LEVEL_TASKS["L4"]))


def test_aliases_are_canonicalised_and_deduplicated():
    assert resolve_tasks("l1", ["T1", "3", "visual_manipulation"]) == ("L1", ["visual_manipulation", "rotate"])


@pytest.mark.parametrize(
    "tasks, message", [(["T99"], "unknown task 'T99'"), (["all", "T1"], "'all' cannot"), ([" "], "task list is empty")]
)
def test_bad_task_lists_fail_before_the_folder_exists(tmp_path, tasks, message):
    out = tmp_path / "data"
    with pytest.raises(ValueError, match=message):
        generate(str(out), tasks=tasks, episodes_per_task=1, env_factory=FAKE)
    assert not out.exists()


def test_bad_partition_fails_before_the_folder_exists(tmp_path):
    with pytest.raises(ValueError, match="unknown partition 'L9'"):
        generate(str(tmp_path / "d"), partition="L9", tasks=["T1"], episodes_per_task=1, env_factory=FAKE)
    assert not (tmp_path / "d").exists()


def test_generation_writes_canonical_task_names(tmp_path):
    root = str(tmp_path / "d")
    generate(root, tasks=["T3", "rearrange"], episodes_per_task=2, chunk_episodes=2, env_factory=FAKE)
    m = read_manifest(root)
    assert sorted(m.counts) == ["rearrange", "rotate"]
    assert m.origin["tasks"] == ["rotate", "rearrange"]


def _config(data: str, **data_fields) -> TrainConfig:
    return TrainConfig(data=DataConfig(path=data, validate_checksums=False, **data_fields))


def test_exclude_tasks_takes_aliases(tmp_path):
    data = write_tiny_dataset(tmp_path / "d")  # tasks rotate (T3) and rearrange (T4)
    assert check_dataset(_config(data, exclude_tasks=["T3"])) == ["rearrange"]
    assert check_dataset(_config(data, tasks=["T4", "rotate"])) == ["rearrange", "rotate"]


def test_exclude_tasks_matches_alias_names_stored_by_old_datasets(tmp_path):
    data = write_tiny_dataset(tmp_path / "d", tasks=("rearrange", "T3"))
    assert check_dataset(_config(data, exclude_tasks=["rotate"])) == ["rearrange"]


def test_import_that_finds_nothing_is_refused(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "wrong" / "notes" / "0").mkdir(parents=True)
    for src, found in (("empty", "found nothing"), ("wrong", "found only notes")):
        with pytest.raises(FileNotFoundError, match=found):
            import_vima(str(tmp_path / src), str(tmp_path / f"out-{src}"))
        assert not os.path.exists(tmp_path / f"out-{src}")
