"""Write episodes into one shard file, atomically.

A shard is written as `<name>.h5.tmp` and renamed to `<name>.h5` only after it is closed and fsynced, so a
visible shard is always complete; an interrupted run leaves at most a `.tmp` that resume deletes. The
object-centric view (crops, boxes, masks) is computed here, once, with the same `extract_objects` that runs on
live observations at inference."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from typing import Any

import h5py
import numpy as np

from midas.contract import ACTION_KEYS
from midas.data.describe import describe_asset
from midas.data.format import (
    COMPRESSION,
    COMPRESSION_LEVEL,
    FORMAT_NAME,
    SCHEMA_VERSION,
    TMP_SUFFIX,
    Episode,
    ShardInfo,
    TrajectoryRecord,
    check_episode,
    dumps_json,
    fsync_dir,
    group_name,
)
from midas.data.objects import VIEWS, ObjectView, extract_objects, extract_prompt_asset
from midas.files import sha256_file

# The HDF5 file-format objects of HDF5 1.10 (readable by 1.10 and later): their chunk indexes are sized to the few
# chunks each dataset has, where the 1.8 default gave every chunked dataset a B-tree node of ~3 kB and every group
# its own heap, two thirds of a shard's bytes (147 kB per trajectory against 49, the same datasets and the same
# compressed chunks; measured on 32 oracle episodes of T1/T4/T12/T9). Writing is a little faster, reading ~30%.
LIBVER = ("v110", "v110")


def obj_ids_of(meta_info: Mapping) -> list[int]:
    """Observation object slots: the ids of obj_id_to_info in its order (VIMA's slot order, spec §9)."""
    return [int(k) for k in meta_info["obj_id_to_info"].keys()]


def _write(group: h5py.Group, name: str, data: np.ndarray, chunks: tuple[int, ...] | None) -> None:
    """Compressed, checksummed (fletcher32, so a flipped byte fails the read) dataset; empty arrays are stored
    contiguous because HDF5 cannot chunk a zero-length axis."""
    if data.size == 0:
        group.create_dataset(name, data=data)
        return
    group.create_dataset(
        name,
        data=data,
        chunks=chunks or data.shape,
        compression=COMPRESSION,
        compression_opts=COMPRESSION_LEVEL,
        fletcher32=True,
    )


def _write_objects(group: h5py.Group, view: ObjectView) -> None:
    _write(group, "crops", view.crops, None)
    _write(group, "bboxes", view.bboxes.astype(np.float32), None)
    _write(group, "mask", view.mask.astype(np.uint8), None)


class ShardWriter:
    """Appends trajectories to `<path>.tmp`; `close()` publishes it as `path` and returns its ShardInfo.

    An `add` that fails validation raises before touching the file, and one that fails while writing removes
    its partial group, so the trajectories already added are never lost or corrupted by a bad episode."""

    def __init__(self, path: str | os.PathLike, max_trajectories: int = 256) -> None:
        if max_trajectories < 1:
            raise ValueError("max_trajectories must be >= 1")
        self.path = os.fspath(path)
        self.tmp_path = self.path + TMP_SUFFIX
        if os.path.exists(self.path):
            raise FileExistsError(f"{self.path} exists; shards are never overwritten")
        self.max_trajectories = max_trajectories
        self.records: list[TrajectoryRecord] = []
        self._file: h5py.File | None = h5py.File(self.tmp_path, "w", libver=LIBVER)
        self._file.attrs["format"] = FORMAT_NAME
        self._file.attrs["schema_version"] = SCHEMA_VERSION
        self._file.attrs["created"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")

    def __len__(self) -> int:
        return len(self.records)

    @property
    def full(self) -> bool:
        return len(self.records) >= self.max_trajectories

    def add(self, ep: Episode) -> TrajectoryRecord:
        if self._file is None:
            raise RuntimeError(f"{self.path}: writer is closed")
        if self.full:
            raise RuntimeError(f"{self.path}: shard is full ({self.max_trajectories} trajectories)")
        check_episode(ep)
        prepared = _prepare(ep)
        name = group_name(len(self.records))
        try:
            _write_group(self._file.create_group(name), ep, prepared)
        except BaseException:
            if name in self._file:
                del self._file[name]
            raise
        rec = TrajectoryRecord(name, ep.task, int(ep.seed), len(ep.actions), ep.source)
        self.records.append(rec)
        return rec

    def close(self) -> ShardInfo | None:
        """Publish the shard. An empty writer publishes nothing (its temp file is removed) and returns None."""
        if self._file is None:
            raise RuntimeError(f"{self.path}: writer is closed")
        if not self.records:
            self.abort()
            return None
        self._file.attrs["index"] = json.dumps(ShardInfo("", len(self.records), 0, "", self.records).to_json())
        self._file.close()
        self._file = None
        fd = os.open(self.tmp_path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        digest, size = sha256_file(self.tmp_path), os.path.getsize(self.tmp_path)
        os.rename(self.tmp_path, self.path)
        fsync_dir(os.path.dirname(os.path.abspath(self.path)))
        return ShardInfo(os.path.basename(self.path), len(self.records), size, digest, list(self.records))

    def abort(self) -> None:
        """Drop the unfinished shard (used when a worker is interrupted or orphaned)."""
        if self._file is not None:
            self._file.close()
            self._file = None
        if os.path.exists(self.tmp_path):
            os.remove(self.tmp_path)

    def __enter__(self) -> ShardWriter:
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        if self._file is not None:
            if exc_type is None:
                self.close()
            else:
                self.abort()


def _prepare(ep: Episode) -> dict[str, Any]:
    """Everything derived (stacked frames, object views, descriptions), computed before the group exists."""
    ids = obj_ids_of(ep.meta_info)
    views = [extract_objects(o["rgb"], o["segm"], ids) for o in ep.observations]
    assets = {}
    for name, asset in ep.prompt_assets.items():
        kind = asset.get("placeholder_type", "object")
        info = asset["segm"].get("obj_info")
        assets[name] = {
            "kind": kind,
            "objects": extract_prompt_asset(asset),
            "description": describe_asset(info) if kind == "object" and isinstance(info, Mapping) else "",
            "obj_info": dumps_json(info),
        }
    return {
        "ids": np.asarray(ids, np.int64),
        "crops": np.stack([v.crops for v in views]),
        "bboxes": np.stack([v.bboxes for v in views]),
        "mask": np.stack([v.mask for v in views]),
        "assets": assets,
        "meta": dumps_json(ep.meta_info),
    }


def _write_group(g: h5py.Group, ep: Episode, prep: dict[str, Any]) -> None:
    g.attrs["task"] = ep.task
    g.attrs["partition"] = ep.partition
    g.attrs["seed"] = int(ep.seed)
    g.attrs["n_steps"] = len(ep.actions)
    g.attrs["success"] = bool(ep.success)
    g.attrs["prompt"] = ep.prompt
    g.attrs["source"] = ep.source
    g.attrs["meta"] = prep["meta"]

    acts = g.create_group("actions")
    for key in ACTION_KEYS:
        data = np.stack([np.asarray(a[key], np.float32).reshape(-1) for a in ep.actions])
        _write(acts, key, data, None)

    obs = g.create_group("obs")
    _write(obs, "ee", np.asarray([int(o["ee"]) for o in ep.observations], np.uint8), None)
    for view in VIEWS:
        rgb = np.stack([np.asarray(o["rgb"][view]) for o in ep.observations])
        segm = np.stack([np.asarray(o["segm"][view]) for o in ep.observations])
        _write(obs, f"rgb/{view}", rgb, (1, *rgb.shape[1:]))
        _write(obs, f"segm/{view}", segm, (1, *segm.shape[1:]))
    objs = obs.create_group("objects")
    objs.create_dataset("obj_ids", data=prep["ids"])
    _write_objects(objs, ObjectView(prep["crops"], prep["bboxes"], prep["mask"]))

    pa = g.create_group("prompt_assets")
    order, start, packed = [], 0, []
    for name, info in prep["assets"].items():
        asset = ep.prompt_assets[name]
        ag = pa.create_group(name)
        view_objs: ObjectView = info["objects"]
        ag.attrs["kind"] = info["kind"]
        ag.attrs["description"] = info["description"]
        ag.attrs["obj_info"] = info["obj_info"]
        for view in VIEWS:
            _write(ag, f"rgb/{view}", np.asarray(asset["rgb"][view]), None)
            _write(ag, f"segm/{view}", np.asarray(asset["segm"][view]), None)
        order.append(
            {
                "name": name,
                "kind": info["kind"],
                "description": info["description"],
                "start": start,
                "stop": start + view_objs.n_objects,
            }
        )
        packed.append(view_objs)
        start += view_objs.n_objects
    po = g.create_group("prompt_objects")
    po.attrs["assets"] = json.dumps(order)  # one attribute read gives the reader every slot range
    if packed:
        all_objs = ObjectView(
            np.concatenate([p.crops for p in packed]),
            np.concatenate([p.bboxes for p in packed]),
            np.concatenate([p.mask for p in packed]),
        )
    else:
        all_objs = ObjectView.empty()
    _write_objects(po, all_objs)
