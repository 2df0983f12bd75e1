"""The VIMA importer on the real released sample, hostile pickles and malformed folders."""

from __future__ import annotations

import glob
import json
import os
import pickle
import re
import shutil

import h5py
import numpy as np
import pytest
from PIL import Image

from midas.data.objects import extract_objects
from midas.data.reader import TrajectoryDataset
from midas.data.safe_pickle import (
    BlockedCallError,
    Placeholder,
    UnsafePickleError,
    load_file,
    loads,
    to_plain,
)
from midas.data.validate import validate_dataset
from midas.data.vima_import import import_vima

SAMPLE = "/work/shared/vima-data-sample"
pytestmark = pytest.mark.skipif(not os.path.isdir(SAMPLE), reason="VIMA sample not available")


class _Evil:
    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


class _SubclassArray:
    def __reduce__(self):
        from numpy._core.multiarray import _reconstruct

        return (_reconstruct, (np.matrix, (0,), b"b"))


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("imp") / "ds")
    report = import_vima(SAMPLE, out, workers=2)
    return out, report


def _source(rel):
    folder = os.path.join(SAMPLE, rel)
    return (
        load_file(os.path.join(folder, "trajectory.pkl")),
        load_file(os.path.join(folder, "obs.pkl")),
        load_file(os.path.join(folder, "action.pkl")),
        folder,
    )


def test_every_sample_trajectory_matches_source(imported):
    out, report = imported
    rels = sorted(os.path.relpath(p, SAMPLE) for p in glob.glob(f"{SAMPLE}/*/[0-9]*"))
    assert report.imported == len(rels) == 7 and report.skipped == []
    ds = TrajectoryDataset(out, load_frames=True)
    by_source = {ds.record(i).source: i for i in range(len(ds))}
    assert sorted(by_source) == rels
    for rel in rels:
        traj, obs, act, folder = _source(rel)
        s = ds[by_source[rel]]
        assert s.prompt == traj["prompt"] and s.n_steps == traj["steps"] and s.seed == traj["seed"]
        for k in ("pose0_position", "pose1_position"):
            np.testing.assert_array_equal(s.actions[k], act[k][:, :2])
        for k in ("pose0_rotation", "pose1_rotation"):
            np.testing.assert_array_equal(s.actions[k], act[k])
        np.testing.assert_array_equal(s.action_low, [0.25, -0.5])
        np.testing.assert_array_equal(s.action_high, [0.75, 0.5])
        assert s.ee == int(obs["ee"][0])
        ids = list(traj["obj_id_to_info"])
        for t in range(traj["steps"] + 1):
            rgb = {
                v: np.asarray(Image.open(f"{folder}/rgb_{v}/{t}.jpg").convert("RGB")).transpose(2, 0, 1)
                for v in ("front", "top")
            }
            segm = {v: obs["segm"][v][t] for v in ("front", "top")}
            for v in ("front", "top"):
                np.testing.assert_array_equal(s.segm[v][t], segm[v])
                np.testing.assert_array_equal(s.rgb[v][t], rgb[v])
            ref = extract_objects(rgb, segm, ids)
            np.testing.assert_array_equal(s.obs_crops[t], ref.crops)
            np.testing.assert_array_equal(s.obs_bboxes[t], ref.bboxes)
            np.testing.assert_array_equal(s.obs_mask[t], ref.mask)
        assert list(s.prompt_assets) == list(traj["prompt_assets"])
        for name, asset in traj["prompt_assets"].items():
            pa = s.prompt_assets[name]
            assert pa.kind == asset["placeholder_type"]
            info = asset["segm"]["obj_info"]
            if pa.kind == "object":
                assert pa.description == f"the {info['obj_color']} {info['obj_name']}" and pa.objects.n_objects == 1
            else:
                assert pa.description is None and pa.objects.n_objects == len(info)
    assert validate_dataset(out) == []


def test_task_aliases_and_meta(imported):
    out, _ = imported
    ds = TrajectoryDataset(out)
    i = next(i for i in range(len(ds)) if ds.record(i).task == "visual_manipulation")
    e = ds.entries[i]
    with h5py.File(os.path.join(out, e.shard)) as f:
        meta = json.loads(f[e.record.group].attrs["meta"])
    assert meta["action_bounds"] == {"low": [0.25, -0.5], "high": [0.75, 0.5]}
    assert meta["modalities"] == ["rgb", "segm"]  # OmegaConf ListConfig recovered
    assert meta["vima_generator_config"]["task_selection"] == "simple_manipulation"  # the old name, kept
    info = next(iter(meta["obj_id_to_info"].values()))
    assert isinstance(info["obj_name"], str) and "texture_name" in info and isinstance(info["obj_profile"], int)


def test_restricted_unpickler_neutralises_reduce(tmp_path):
    marker = tmp_path / "pwned"
    with pytest.raises(BlockedCallError, match=r"blocked callable (posix|os)\.system"):
        loads(pickle.dumps({"a": _Evil(str(marker)), "b": [1, 2]}))  # refused wherever it appears
    assert not marker.exists()
    for payload, name in (
        (b"cbuiltins\neval\n(S'1+1'\ntR.", "builtins.eval"),
        (b"csubprocess\nPopen\n((S'true'\nltR.", "subprocess.Popen"),
    ):
        with pytest.raises(BlockedCallError, match=f"blocked callable {name}"):
            loads(payload)
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps([_Evil(str(marker))]))
    with pytest.raises(BlockedCallError, match=f"{path}: blocked callable"):
        load_file(str(path))  # the refusal names the file
    ok = loads(b"cvimasim.tasks.X\nEnum\n(S'red'\ntR.")  # the released data's own classes are only recorded
    assert isinstance(ok, Placeholder) and to_plain(ok) == "red"
    with pytest.raises(pickle.UnpicklingError):
        loads(b"\x80\x04\x95")  # truncated
    with pytest.raises(UnsafePickleError):
        loads(pickle.dumps(_SubclassArray()))  # array reconstruction for anything but ndarray refused
    with pytest.raises(pickle.UnpicklingError, match="persistent"):
        loads(b"(P0\nt.")


def test_to_plain_recovers_omegaconf_and_enums():
    traj = load_file(f"{SAMPLE}/rotate/000000/trajectory.pkl")
    assert isinstance(traj["modalities"], Placeholder)
    plain = to_plain(traj)
    assert plain["modalities"] == ["rgb", "segm"]
    info = plain["obj_id_to_info"][5]
    assert info["obj_profile"] == -1 and info["obj_size_range"]["low"][2] == pytest.approx(0.036)
    assert info["obj_replace_fn"]["kwargs"] == {"fname": "capital_letter_t.obj"}


def _copy_traj(dst, rel="rotate/000000"):
    shutil.copytree(os.path.join(SAMPLE, rel), dst)


def test_malformed_trajectories_are_skipped_and_reported(tmp_path):
    src, out = tmp_path / "src", str(tmp_path / "out")
    marker = tmp_path / "pwned"
    _copy_traj(src / "rotate" / "000000")
    _copy_traj(src / "rotate" / "000001")
    os.remove(src / "rotate" / "000001" / "action.pkl")
    _copy_traj(src / "rotate" / "000002")
    p = src / "rotate" / "000002" / "trajectory.pkl"
    p.write_bytes(p.read_bytes()[:5000])
    _copy_traj(src / "rotate" / "000003")
    (src / "rotate" / "000003" / "trajectory.pkl").write_bytes(pickle.dumps(_Evil(str(marker))))
    _copy_traj(src / "rotate" / "000004")  # hostile object hidden inside an otherwise valid trajectory
    obs = load_file(str(src / "rotate" / "000004" / "obs.pkl"))
    obs["extra"] = _Evil(str(marker))
    (src / "rotate" / "000004" / "obs.pkl").write_bytes(pickle.dumps(obs))
    _copy_traj(src / "rotate" / "000005")
    os.remove(src / "rotate" / "000005" / "rgb_top" / "1.jpg")
    _copy_traj(src / "same_color" / "000000")  # old task name: imported under the new one
    _copy_traj(src / "stack_blocks" / "000000")  # unknown task
    report = import_vima(str(src), out)
    assert not marker.exists()
    reasons = {s.source: s.reason for s in report.skipped}
    assert sorted(reasons) == [
        "rotate/000001",
        "rotate/000002",
        "rotate/000003",
        "rotate/000004",
        "rotate/000005",
        "stack_blocks/000000",
    ]
    assert "action.pkl missing" in reasons["rotate/000001"]
    assert "trajectory.pkl unreadable" in reasons["rotate/000002"]
    assert re.search(r"trajectory.pkl refused: blocked callable (posix|os)\.system", reasons["rotate/000003"])
    assert re.search(r"obs.pkl refused: blocked callable (posix|os)\.system", reasons["rotate/000004"])
    assert "1.jpg" in reasons["rotate/000005"] and "unknown task" in reasons["stack_blocks/000000"]
    assert report.imported == 2
    ds = TrajectoryDataset(out)
    assert sorted(ds.record(i).task for i in range(2)) == ["rotate", "same_texture"]
    # Resume: nothing imported twice; a repaired trajectory is picked up.
    shutil.rmtree(src / "rotate" / "000001")
    _copy_traj(src / "rotate" / "000001")
    again = import_vima(str(src), out)
    assert again.imported == 1 and again.already_present == 2 and len(again.skipped) == 5
    assert len(TrajectoryDataset(out)) == 3 and validate_dataset(out) == []
