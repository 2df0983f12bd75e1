"""Issue 40 on the data side: a manifest that no longer says what its shards hold, a copied shard, and a
same-size corrupted shard are seen on opening (or by `data validate`) and repaired by a rerun of generate."""

from __future__ import annotations

import json
import os
import shutil

import pytest
from test_data_faults import ARGS, _copy, _episodes

from midas.cli import main
from midas.data.format import DatasetError
from midas.data.generate import generate
from midas.data.manifest import manifest_path, read_manifest
from midas.data.reader import TrajectoryDataset
from midas.data.validate import validate_dataset


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> str:
    root = str(tmp_path_factory.mktemp("cross") / "ref")
    generate(root, workers=1, **ARGS)
    return root


def _edit(root: str, change) -> None:
    path = manifest_path(root)
    d = json.loads(open(path).read())
    change(d)
    with open(path, "w") as fh:
        json.dump(d, fh)


def _last_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err, err
    return err.splitlines()[-1]


def test_edited_counts_are_refused_by_info_validate_and_opening_and_a_rerun_rewrites_them(reference, tmp_path, capsys):
    root = _copy(reference, tmp_path / "d")
    _edit(root, lambda d: d.update(counts={k: v + 5 for k, v in d["counts"].items()}))
    assert main(["data", "info", root]) == 3
    assert "counts" in (line := _last_line(capsys)) and "does not match its shard entries" in line
    assert main(["data", "validate", root]) != 0
    with pytest.raises(DatasetError, match="edited by hand"):
        TrajectoryDataset(root)
    report = generate(root, workers=1, **ARGS)
    assert report.generated == 0 and validate_dataset(root) == []
    assert read_manifest(root).counts == {"rearrange": 10, "rotate": 10}


def test_an_edited_task_column_is_refused_on_opening_and_restored_by_a_rerun(reference, tmp_path):
    root = _copy(reference, tmp_path / "d")

    def swap(d):  # the first shard's trajectories said to be of another task, the summary edited to agree
        shard = d["shards"][0]
        shard["task"] = ["novel_adj"] * len(shard["task"])
        counts: dict = {}
        for s in d["shards"]:
            for t in s["task"]:
                counts[t] = counts.get(t, 0) + 1
        d["counts"] = dict(sorted(counts.items()))
        d["tasks"] = list(d["counts"])

    _edit(root, swap)
    name = read_manifest(root).shards[0].name
    assert any(name == p.shard and "task / seed / n_steps differ" in p.message for p in validate_dataset(root))
    ds = TrajectoryDataset(root)
    with pytest.raises(DatasetError, match=f"shard {name}: its manifest entry does not list what the shard holds"):
        [ds[i] for i in range(len(ds))]
    ds.close()
    report = generate(root, workers=1, **ARGS)
    assert any("restored from it" in r for r in report.repaired) and report.generated == 0
    assert validate_dataset(root) == [] and _episodes(root) == _episodes(reference)


def test_a_copied_shard_is_not_adopted_and_a_listed_copy_is_refused(reference, tmp_path):
    root = _copy(reference, tmp_path / "d")
    first = read_manifest(root).shards[0].name
    copy = "shard-0099-0099.h5"
    shutil.copy2(os.path.join(root, first), os.path.join(root, copy))
    assert generate(root, workers=1, **ARGS).generated == 0
    assert copy not in {s.name for s in read_manifest(root).shards}
    assert len(TrajectoryDataset(root)) == 20  # not 20 + the copy's
    from midas.data.manifest import shard_index

    _edit(root, lambda d: d["shards"].append(shard_index(os.path.join(root, copy)).to_json()))
    with pytest.raises(DatasetError, match=f"listed in both {first} and {copy}"):
        TrajectoryDataset(root)
    assert validate_dataset(root)[0].message.startswith(f"{manifest_path(root)}: trajectory")
    generate(root, workers=1, **ARGS)  # the rerun stops listing it
    assert len(TrajectoryDataset(root)) == 20 and validate_dataset(root, checksums=False)[0].severity == "warning"


def test_a_same_size_corrupted_shard_is_repaired_by_a_rerun(reference, tmp_path):
    root = _copy(reference, tmp_path / "d")
    name = read_manifest(root).shards[1].name
    path = os.path.join(root, name)
    with open(path, "r+b") as fh:
        fh.seek(os.path.getsize(path) // 2)
        byte = fh.read(1)
        fh.seek(-1, 1)
        fh.write(bytes([byte[0] ^ 0xFF]))
    assert validate_dataset(root)
    report = generate(root, workers=1, **ARGS)
    assert any(name in r and "sha256 does not match" in r for r in report.repaired)
    assert validate_dataset(root) == [] and _episodes(root) == _episodes(reference)
