"""Writer -> manifest -> reader round trip, object views, checksums and damage detection."""

from __future__ import annotations

import json
import os

import h5py
import numpy as np
import pytest
from test_data_helpers import synthetic_episode
from torch.utils.data import DataLoader

from midas.contract import ACTION_KEYS
from midas.data import validate
from midas.data.describe import describe_asset, describe_object
from midas.data.format import DatasetError, json_safe
from midas.data.manifest import Manifest, read_manifest, reconcile, write_manifest
from midas.data.objects import MIN_PIXELS, crop_object, extract_objects, extract_prompt_asset, scene_slots
from midas.data.reader import FramedSample, StreamingTrajectoryDataset, TrajectoryDataset, train_val_split
from midas.data.validate import SCHEMA_RECORD, validate_dataset
from midas.data.writer import ShardWriter, sha256_file


def _write_dataset(root, episodes, shard_size=4) -> Manifest:
    os.makedirs(root, exist_ok=True)
    m = Manifest(origin={"kind": "test"})
    for k in range(0, len(episodes), shard_size):
        w = ShardWriter(os.path.join(root, f"shard-000-{k // shard_size:05d}.h5"), shard_size)
        for ep in episodes[k : k + shard_size]:
            w.add(ep)
        m.shards.append(w.close())
    write_manifest(root, m)
    return m


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("ds"))
    episodes = [synthetic_episode(s, task=("rotate" if s % 2 else "rearrange")) for s in range(10)]
    _write_dataset(root, episodes)
    return root, episodes


def test_round_trip_arrays_equal(dataset):
    root, episodes = dataset
    ds = TrajectoryDataset(root, load_frames=True)
    assert len(ds) == len(episodes)
    for i, ep in enumerate(episodes):
        s = ds[i]
        assert isinstance(s, FramedSample)
        assert (s.task, s.prompt, s.seed, s.partition, s.n_steps) == (
            ep.task,
            ep.prompt,
            ep.seed,
            "train",
            len(ep.actions),
        )
        for k in ACTION_KEYS:
            np.testing.assert_array_equal(s.actions[k], np.stack([a[k] for a in ep.actions]).astype(np.float32))
        for v in ("front", "top"):
            np.testing.assert_array_equal(s.rgb[v], np.stack([o["rgb"][v] for o in ep.observations]))
            np.testing.assert_array_equal(s.segm[v], np.stack([o["segm"][v] for o in ep.observations]))
        np.testing.assert_array_equal(s.action_low, [0.25, -0.5])
        assert list(s.prompt_assets) == list(ep.prompt_assets)


def test_crop_box_is_the_extent_of_the_mask_pixels():
    """The box comes from row/column projections; it must be exactly the min/max of the mask's pixel
    coordinates, for scattered and tiny masks too (stored datasets were cropped with those coordinates)."""
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (3, 128, 256), dtype=np.uint8)
    checked = 0
    for _ in range(300):
        mask = rng.random((128, 256)) < rng.choice([1e-4, 1e-3, 1e-2])
        out = crop_object(rgb, mask)
        ys, xs = np.nonzero(mask)
        if ys.size < MIN_PIXELS:
            assert out is None
            continue
        y0, y1, x0, x1 = ys.min(), ys.max(), xs.min(), xs.max()
        np.testing.assert_array_equal(out[1], [(x0 + x1) // 2, (y0 + y1) // 2, y1 - y0, x1 - x0])
        checked += 1
    assert checked > 100


def test_stored_object_views_equal_extract_objects(dataset):
    root, episodes = dataset
    ds = TrajectoryDataset(root)
    hidden = 0
    for i, ep in enumerate(episodes):
        s = ds[i]
        ids = list(ep.meta_info["obj_id_to_info"])
        for t, obs in enumerate(ep.observations):
            ref = extract_objects(obs["rgb"], obs["segm"], ids)
            got = s.step_objects(t)
            np.testing.assert_array_equal(got.crops, ref.crops)
            np.testing.assert_array_equal(got.bboxes, ref.bboxes)
            np.testing.assert_array_equal(got.mask, ref.mask)
        assert s.obs_mask.dtype == bool
        hidden += int((~s.obs_mask).sum())
        for name, asset in ep.prompt_assets.items():
            ref = extract_prompt_asset(asset)
            got = s.prompt_assets[name]
            np.testing.assert_array_equal(got.objects.crops, ref.crops)
            np.testing.assert_array_equal(got.objects.bboxes, ref.bboxes)
            np.testing.assert_array_equal(got.objects.mask, ref.mask)
            assert got.kind == asset["placeholder_type"]
        assert s.prompt_assets["dragged_obj"].description == "the red and blue stripe letter V"
        assert s.prompt_assets["scene"].description is None
        assert s.prompt_assets["scene"].objects.n_objects == 2
    assert hidden > 0  # objects absent from a view really are masked out


def test_manifest_counts_and_checksums(dataset):
    root, episodes = dataset
    m = read_manifest(root)
    raw = json.load(open(os.path.join(root, "manifest.json")))
    assert raw["counts"] == {"rearrange": 5, "rotate": 5} and raw["total"] == 10
    assert raw["tasks"] == ["rearrange", "rotate"] and raw["schema_version"] == 1
    for s in m.shards:
        path = os.path.join(root, s.name)
        assert s.sha256 == sha256_file(path) and s.bytes == os.path.getsize(path)
    assert sorted(t.seed for s in m.shards for t in s.trajectories) == list(range(10))
    assert validate_dataset(root) == []


def test_meta_is_json_safe_and_keeps_object_order(dataset):
    root, episodes = dataset
    with h5py.File(os.path.join(root, "shard-000-00000.h5")) as f:
        meta = json.loads(f["traj_000000"].attrs["meta"])
        ids = f["traj_000000/obs/objects/obj_ids"][()]
    assert list(meta["obj_id_to_info"]) == ["5", "6", "7"] and ids.tolist() == [5, 6, 7]
    assert meta["obj_id_to_info"]["5"]["obj_replace_fn"] == "builtins.len"  # callables become names


def test_scene_slots_match_shape_and_texture_and_refuse_ambiguity():
    table = {
        "5": {"obj_name": "bowl", "texture_name": "red"},
        "6": {"obj_name": "heart", "texture_name": "tiger"},
        "7": {"obj_name": "heart", "texture_name": "tiger"},
    }
    assert scene_slots({"obj_id": 0, "obj_name": "bowl", "obj_color": "red"}, table).tolist() == [0]
    scene = [
        {"obj_id": 2, "obj_name": "heart", "obj_color": "tiger"},  # two such on the table: no target
        {"obj_id": 5, "obj_name": "bowl", "obj_color": "blue"},  # id 5 is on the table, but not this bowl
        {"obj_id": 9, "obj_name": "bowl", "obj_color": "red"},
    ]
    assert scene_slots(scene, table).tolist() == [-1, -1, 0]
    assert scene_slots(None, table).tolist() == []


def test_prompt_objects_name_their_table_slot(tmp_path):
    ep = synthetic_episode(0)
    ep.meta_info["obj_id_to_info"] = {
        5: {"obj_name": "bowl", "texture_name": "red"},
        6: {"obj_name": "letter V", "texture_name": "red and blue stripe"},  # the dragged object's picture
        7: {"obj_name": "heart", "texture_name": "red"},
    }
    _write_dataset(str(tmp_path), [ep])
    assert TrajectoryDataset(tmp_path)[0].prompt_assets["dragged_obj"].scene_slots is None  # not read unless asked
    sample = TrajectoryDataset(tmp_path, scene_slots=True)[0]
    assert sample.prompt_assets["dragged_obj"].scene_slots.tolist() == [1]
    assert sample.prompt_assets["scene"].scene_slots.tolist() == [0, -1]  # bowl red; no tiger heart on the table


def test_task_filter_split_and_streaming(dataset):
    root, _ = dataset
    assert {TrajectoryDataset(root, tasks=["rotate"])[i].task for i in range(5)} == {"rotate"}
    with pytest.raises(ValueError, match="not in dataset"):
        TrajectoryDataset(root, tasks=["twist"])
    full = TrajectoryDataset(root)
    tr, va = train_val_split(full, 0.3, seed=1)
    tr2, va2 = train_val_split(full, 0.3, seed=1)
    assert tr.indices == tr2.indices and va.indices == va2.indices
    assert sorted(tr.indices + va.indices) == list(range(10)) and 0 < len(va.indices) < 10
    val_seeds = {full.record(i).seed for i in va.indices}
    assert {
        TrajectoryDataset(root, split="val", val_fraction=0.3, split_seed=1)[i].seed for i in range(len(va.indices))
    } == val_seeds
    # Streaming: 2 ranks x 2 workers see every trajectory at most once, and both ranks the same number.
    seen = []
    for rank in range(2):
        st = StreamingTrajectoryDataset(root, rank=rank, world_size=2, shuffle=True, seed=3)
        got = [s.seed for s in DataLoader(st, batch_size=None, num_workers=2)]
        assert len(got) == len(st) == 5
        seen += got
    assert sorted(seen) == list(range(10))


def test_dataloader_workers_after_parent_opened_handles(dataset):
    root, _ = dataset
    ds = TrajectoryDataset(root)
    direct = [ds[i].seed for i in range(len(ds))]  # opens handles in the parent before the fork
    loader = DataLoader(ds, batch_size=3, num_workers=2, collate_fn=lambda b: [s.seed for s in b])
    assert [x for batch in loader for x in batch] == direct


def test_bad_episode_raises_and_loses_nothing(tmp_path):
    w = ShardWriter(str(tmp_path / "shard-000-00000.h5"), 4)
    w.add(synthetic_episode(0))
    bad = synthetic_episode(1)
    bad.observations[1]["rgb"]["top"] = bad.observations[1]["rgb"]["top"][:, :64]
    with pytest.raises(ValueError, match=r"observations\[1\].rgb.top: shape"):
        w.add(bad)
    bad2 = synthetic_episode(2)
    del bad2.actions[0]["pose1_rotation"]
    with pytest.raises(ValueError, match="lacks 'pose1_rotation'"):
        w.add(bad2)
    w.add(synthetic_episode(3))
    info = w.close()
    assert not os.path.exists(w.tmp_path) and info.n_trajectories == 2
    write_manifest(str(tmp_path), Manifest({"kind": "test"}, [info]))
    assert [TrajectoryDataset(str(tmp_path))[i].seed for i in range(2)] == [0, 3]


def _damaged_copy(src_root, dst_root):
    os.makedirs(dst_root)
    for name in os.listdir(src_root):
        with open(os.path.join(src_root, name), "rb") as a, open(os.path.join(dst_root, name), "wb") as b:
            b.write(a.read())


def test_truncated_shard_is_named(dataset, tmp_path):
    root = str(tmp_path / "d")
    _damaged_copy(dataset[0], root)
    path = os.path.join(root, "shard-000-00001.h5")
    ds = TrajectoryDataset(root)  # opened while intact ...
    os.truncate(path, os.path.getsize(path) // 2)
    problems = validate_dataset(root)
    assert len(problems) == 1 and problems[0].shard == "shard-000-00001.h5" and "truncated" in problems[0].message
    ds[0]  # ... other shards still read
    with pytest.raises(DatasetError, match="shard-000-00001.h5"):
        ds[4]
    with pytest.raises(DatasetError, match=r"shard shard-000-00001.h5 is \d+ bytes on disk.*truncated.*rerun"):
        TrajectoryDataset(root)  # opening a damaged dataset fails at once, before any epoch


def test_corrupted_shard_is_named(dataset, tmp_path):
    root = str(tmp_path / "d")
    _damaged_copy(dataset[0], root)
    path = os.path.join(root, "shard-000-00002.h5")
    with h5py.File(path, "r") as f:
        offset = f["traj_000000/obs/objects/crops"].id.get_chunk_info(0).byte_offset
    with open(path, "r+b") as fh:
        fh.seek(offset + 10)
        byte = fh.read(1)
        fh.seek(offset + 10)
        fh.write(bytes([byte[0] ^ 0xFF]))
    problems = validate_dataset(root)
    assert [(p.shard, "sha256" in p.message) for p in problems] == [("shard-000-00002.h5", True)]
    with pytest.raises(DatasetError, match="shard-000-00002.h5, traj_000000"):
        TrajectoryDataset(root)[8]


def test_a_schema_checked_shard_is_checked_again_only_when_its_bytes_or_entry_change(dataset, tmp_path, monkeypatch):
    root = str(tmp_path / "d")
    _damaged_copy(dataset[0], root)
    if os.path.exists(os.path.join(root, SCHEMA_RECORD)):
        os.remove(os.path.join(root, SCHEMA_RECORD))
    groups = []
    check_group = validate._check_group
    monkeypatch.setattr(validate, "_check_group", lambda g, *a: groups.append(g.name) or check_group(g, *a))

    def checked(**kw) -> int:
        groups.clear()
        assert validate_dataset(root, **kw) == []
        return len(groups)

    assert checked() == 10 and os.path.exists(os.path.join(root, SCHEMA_RECORD))
    assert checked() == 0  # same bytes, same entries: the record stands in for the schema check
    assert checked(checksums=False) == 10  # bytes not verified: the record is not consulted
    assert checked(deep=True) == 10  # asked for everything
    # The manifest now says something else about shard 1: its entry is checked again, and the change is caught.
    m = read_manifest(root)
    m.shards[1].trajectories[0].n_steps += 1
    write_manifest(root, m)
    groups.clear()
    problems = validate_dataset(root)
    assert [p.shard for p in problems] == ["shard-000-00001.h5"] and "n_steps differ" in problems[0].message
    assert len(groups) == 4  # shard 1's four groups; shards 0 and 2 stay recorded
    m.shards[1].trajectories[0].n_steps -= 1
    write_manifest(root, m)
    assert checked() == 4
    # Changed bytes fail the sha256 before any record is looked at.
    path = os.path.join(root, "shard-000-00002.h5")
    with open(path, "r+b") as fh:
        fh.seek(os.path.getsize(path) // 2)
        byte = fh.read(1)
        fh.seek(-1, os.SEEK_CUR)
        fh.write(bytes([byte[0] ^ 0xFF]))
    assert [p.shard for p in validate_dataset(root)] == ["shard-000-00002.h5"]
    with open(path, "r+b") as fh:
        fh.seek(os.path.getsize(path) // 2)
        fh.write(byte)
    assert checked() == 2  # the failed shard left the record
    # A damaged record is an empty one (a full check, then a good record); an unwritable folder checks in full.
    with open(os.path.join(root, SCHEMA_RECORD), "w") as fh:
        fh.write("{not json")
    assert checked() == 10 and checked() == 0

    def unwritable(*a, **kw):
        raise PermissionError("read-only")

    os.remove(os.path.join(root, SCHEMA_RECORD))
    monkeypatch.setattr(validate.tempfile, "NamedTemporaryFile", unwritable)
    assert checked() == 10 and checked() == 10 and not os.path.exists(os.path.join(root, SCHEMA_RECORD))


def test_reconcile_deletes_tmp_and_adopts_unlisted(dataset, tmp_path):
    root = str(tmp_path / "d")
    _damaged_copy(dataset[0], root)
    m = read_manifest(root)
    dropped = m.shards.pop()  # as if the run died between rename and manifest update
    write_manifest(root, m)
    open(os.path.join(root, "shard-000-00009.h5.tmp"), "wb").write(b"half")
    kinds = sorted(p.severity for p in validate_dataset(root))
    assert kinds == ["warning", "warning"]
    m2 = reconcile(root, read_manifest(root), log=lambda _: None)
    assert [s.name for s in m2.shards][-1] == dropped.name and m2.total == 10
    assert not os.path.exists(os.path.join(root, "shard-000-00009.h5.tmp"))
    assert validate_dataset(root) == []


def test_reconcile_tolerates_an_unfinished_shard_that_vanishes_under_it(dataset, tmp_path, monkeypatch):
    """A Ray straggler of a killed run drops its unfinished shard on its own; if it does so between reconcile's
    listing and its delete, the resume goes on (it failed with FileNotFoundError in test_ray once)."""
    root = str(tmp_path / "d")
    _damaged_copy(dataset[0], root)
    listing = os.listdir
    monkeypatch.setattr(os, "listdir", lambda p: [*listing(p), "shard-001-00000.h5.tmp"])  # listed, already gone
    m = reconcile(root, read_manifest(root), log=lambda _: None)
    assert m.total == 10


def test_a_resume_claims_the_folder_before_it_reconciles(dataset, tmp_path, monkeypatch):
    """The run token is replaced before `reconcile` looks at the folder, so no straggler of the killed run can
    rename a shard while the resume decides what is stray."""
    import midas.data.parallel as parallel

    root = str(tmp_path / "d")
    _damaged_copy(dataset[0], root)
    seen = []
    real = parallel.reconcile
    monkeypatch.setattr(parallel, "reconcile", lambda r, m, log: seen.append(parallel.run_token(r)) or real(r, m, log))
    out = parallel.open_output(root, read_manifest(root).origin, lambda old, new: None)
    out.close()
    assert seen == [out.token] and out.token


def test_describe_and_json_safe():
    assert describe_object("red and blue stripe", "letter V") == "the red and blue stripe letter V"
    assert describe_asset({"obj_id": 0, "obj_name": "bowl", "obj_color": "gray"}) == "the gray bowl"
    with pytest.raises(ValueError):
        describe_object("", "bowl")
    assert json_safe({1: np.float32(0.5), "a": (np.arange(2), float("nan"))}) == {"1": 0.5, "a": [[0, 1], "nan"]}


def test_order_is_seed_major_whatever_the_shard_layout(tmp_path):
    """Two workers may write the same episodes into shards in either order; the dataset order must not care,
    and a prefix (what data.max_trajectories keeps) must mix the tasks."""
    episodes = [synthetic_episode(s, task=t, n_steps=1) for t in ("rotate", "rearrange") for s in range(6)]
    orders = []
    for name, layout in (("a", episodes), ("b", episodes[::-1])):
        root = tmp_path / name
        root.mkdir()
        m = Manifest(origin={"kind": "test"})
        for k in range(0, len(layout), 4):
            w = ShardWriter(str(root / f"shard-{k // 4:03d}-00000.h5"), 4)
            for ep in layout[k : k + 4]:
                w.add(ep)
            m.shards.append(w.close())
        write_manifest(str(root), m)
        ds = TrajectoryDataset(root)
        orders.append([(ds.record(i).seed, ds.record(i).task) for i in range(len(ds))])
    assert orders[0] == orders[1]
    assert orders[0] == sorted(orders[0])
    assert {task for _, task in orders[0][:2]} == {"rotate", "rearrange"}
