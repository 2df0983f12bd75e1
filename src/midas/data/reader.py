"""Trajectory datasets over a manifest: random access (`TrajectoryDataset`) and streaming (`StreamingTrajectoryDataset`).

Both return `midas.data.sample.Sample`, built from the stored object-centric view only, so a sample costs a few
small decompressions and no image decoding. HDF5 handles are opened lazily and per process: a handle inherited
across fork is never used (HDF5 state does not survive fork), which is what makes DataLoader workers safe."""

from __future__ import annotations

import hashlib
import json
import os
import random
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset, IterableDataset, Subset, get_worker_info

from midas.contract import ACTION_KEYS
from midas.data.format import ACTION_DIMS, DatasetError, ShardInfo, TrajectoryRecord
from midas.data.manifest import REPAIR, read_manifest, shard_damage, trajectory_key
from midas.data.objects import TURN_CLASSES, VIEWS, ObjectView, scene_slots, turn_classes, turn_partner
from midas.data.sample import PromptAssetObjects, Sample

SPLITS = ("train", "val")


@dataclass
class FramedSample(Sample):
    """A Sample plus its full frames, for video and inspection (`load_frames=True`).

    rgb:  view -> uint8 (T+1, 3, 128, 256);  segm: view -> uint8 (T+1, 128, 256)"""

    rgb: dict[str, np.ndarray] = field(default_factory=dict)
    segm: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class _Entry:
    shard: str
    record: TrajectoryRecord


def is_val(rec: TrajectoryRecord, val_fraction: float, seed: int = 0) -> bool:
    """Deterministic per-trajectory split: a hash of (seed, key) below val_fraction. Adding trajectories to a
    dataset never moves an existing one between train and val."""
    digest = hashlib.sha256(f"{seed}:{trajectory_key(rec)}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2**64 < val_fraction


class _ShardFiles:
    """Per-process cache of open shard files. After fork (pid changed) the inherited handles are dropped
    unused and the child opens its own."""

    def __init__(self, root: str, sizes: dict[str, tuple[int, str]]) -> None:
        self.root, self.sizes = root, sizes
        self._pid = os.getpid()
        self._files: dict[str, h5py.File] = {}

    def get(self, shard: str) -> h5py.File:
        if self._pid != os.getpid():
            self._files, self._pid = {}, os.getpid()
        f = self._files.get(shard)
        if f is None:
            path = os.path.join(self.root, shard)
            try:
                size = os.path.getsize(path)
            except OSError as exc:
                raise DatasetError(f"shard {shard}: missing ({exc.strerror})") from exc
            listed, contents = self.sizes[shard]
            if size != listed:
                raise DatasetError(
                    f"shard {shard}: {size} bytes on disk, manifest says {listed} (truncated or replaced)"
                )
            try:
                f = h5py.File(path, "r")
                own = ShardInfo.from_json(json.loads(f.attrs["index"]))
            except (OSError, KeyError, ValueError) as exc:
                raise DatasetError(f"shard {shard}: cannot open: {exc}") from exc
            if own.contents_digest() != contents:  # one attribute per file: an edited manifest entry shows here
                f.close()
                raise DatasetError(
                    f"shard {shard}: its manifest entry does not list what the shard holds (tasks, seeds or steps "
                    f"edited?); {REPAIR} (it restores the entry from the shard)"
                )
            self._files[shard] = f
        return f

    def close(self) -> None:
        if self._pid == os.getpid():
            for f in self._files.values():
                f.close()
        self._files = {}

    def __getstate__(self) -> dict[str, Any]:
        return {"root": self.root, "sizes": self.sizes}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["root"], state["sizes"])  # type: ignore[misc]


def _read_objects(g: h5py.Group) -> ObjectView:
    return ObjectView(g["crops"][()], g["bboxes"][()], g["mask"][()].astype(bool))


def _scene_slots(g: h5py.Group, name: str, n_objects: int, table: dict) -> np.ndarray:
    """The table slot of each object of prompt asset `name` (`scene_slots`); all -1 where its `obj_info` is not
    stored or does not list one entry per object slot."""
    asset = g.get(f"prompt_assets/{name}")
    info = None if asset is None else asset.attrs.get("obj_info")
    slots = scene_slots(json.loads(info), table) if info else np.empty(0, np.int64)
    return slots if len(slots) == n_objects else np.full(n_objects, -1, np.int64)


def _turns(g: h5py.Group, name: str, n_objects: int, first_rotation: np.ndarray | None) -> np.ndarray:
    """The turn targets of after-picture `name` (`PromptAssetObjects.turn`): the classes of the trajectory's first
    place rotation, seen through each object's symmetry; all False where that is unknown.

    Why the first action: the stored pictures hold no pose, and T9 twist (the one task with before/after pairs)
    turns every demonstration by the same angle A and its oracle's first action turns the first target by the same
    -A (yaw - A, `midas.bench.tasks.twist`), which is the yaw from the before- to the after-picture."""
    from midas.bench.assets.shapes import get_shape  # only here: reading without turn targets imports no shapes

    asset = g.get(f"prompt_assets/{name}")
    info = None if asset is None else asset.attrs.get("obj_info")
    listed = json.loads(info) if info else []
    listed = [listed] if isinstance(listed, dict) else listed
    out = np.zeros((n_objects, TURN_CLASSES), bool)
    if first_rotation is None or len(listed) != n_objects:
        return out
    x, y, z, w = (float(v) for v in first_rotation)
    turn = 2.0 * np.arctan2(z, w)  # a yaw-only (x, y, z, w) quaternion; q and -q give turns 2π apart
    for i, o in enumerate(listed):
        try:
            out[i] = turn_classes(turn, get_shape(str(o.get("obj_name"))).symmetry)
        except KeyError:  # a shape this benchmark does not know: its symmetry, and so the target, is unknown
            pass
    return out


def _prompt_assets(
    g: h5py.Group, table: dict, actions: dict[str, np.ndarray], scene_slots: bool, turns: bool
) -> dict[str, PromptAssetObjects]:
    """The trajectory's prompt assets, each its slice of the stored prompt objects, with the matching and turn
    targets `read_sample` was asked for."""
    pg = g["prompt_objects"]
    po = _read_objects(pg)
    assets = {
        a["name"]: PromptAssetObjects(
            a["kind"],
            ObjectView(
                po.crops[a["start"] : a["stop"]], po.bboxes[a["start"] : a["stop"]], po.mask[a["start"] : a["stop"]]
            ),
            a["description"] or None,
            _scene_slots(g, a["name"], a["stop"] - a["start"], table) if scene_slots else None,
        )
        for a in json.loads(pg.attrs["assets"])
    }
    if turns:
        first = actions["pose1_rotation"][0] if len(actions["pose1_rotation"]) else None
        for name, asset in assets.items():
            if turn_partner(name) in assets:
                asset.turn = _turns(g, name, asset.objects.n_objects, first)
    return assets


def read_sample(
    f: h5py.File, shard: str, group: str, load_frames: bool = False, scene_slots: bool = False, turns: bool = False
) -> Sample:
    """Decode one trajectory group; any HDF5 or schema failure becomes a DatasetError naming shard and group.
    `scene_slots`: also name each prompt object's table slot (`PromptAssetObjects.scene_slots`, the matching loss's
    targets), one more group and attribute read per prompt asset (~40% more time per trajectory); else None.
    `turns`: also give each after-picture with a before-picture its turn (`PromptAssetObjects.turn`, the turn
    loss's targets, `_turns`), one more attribute read per such picture; else None."""
    try:
        g = f[group]
        meta = json.loads(g.attrs["meta"])
        actions = {k: g[f"actions/{k}"][()] for k in ACTION_KEYS}
        obs = _read_objects(g["obs/objects"])
        ee = g["obs/ee"][()]
        assets = _prompt_assets(g, meta.get("obj_id_to_info") or {}, actions, scene_slots, turns)
        bounds = meta.get("action_bounds") or {}
        kwargs: dict[str, Any] = dict(
            task=str(g.attrs["task"]),
            prompt=str(g.attrs["prompt"]),
            prompt_assets=assets,
            obs_crops=obs.crops,
            obs_bboxes=obs.bboxes,
            obs_mask=obs.mask,
            ee=int(ee[0]),
            actions=actions,
            seed=int(g.attrs["seed"]),
            partition=str(g.attrs["partition"]),
        )
        if "low" in bounds and "high" in bounds:
            kwargs["action_low"] = np.asarray(bounds["low"], np.float32)[:2]
            kwargs["action_high"] = np.asarray(bounds["high"], np.float32)[:2]
        if load_frames:
            kwargs["rgb"] = {v: g[f"obs/rgb/{v}"][()] for v in VIEWS}
            kwargs["segm"] = {v: g[f"obs/segm/{v}"][()] for v in VIEWS}
            sample: Sample = FramedSample(**kwargs)
        else:
            sample = Sample(**kwargs)
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise DatasetError(f"shard {shard}, {group}: unreadable trajectory: {exc}") from exc
    t = sample.n_steps
    if obs.crops.shape[0] != t + 1 or any(a.shape != (t, ACTION_DIMS[k]) for k, a in actions.items()):
        raise DatasetError(f"shard {shard}, {group}: {t} actions but {obs.crops.shape[0]} observation steps")
    return sample


def _entries(
    root: str, tasks: Sequence[str] | None, split: str | None, val_fraction: float, split_seed: int
) -> tuple[list[_Entry], dict[str, int]]:
    if split is not None and split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS} or None, not {split!r}")
    manifest = read_manifest(root)
    for s in manifest.shards:  # the cheap checks, one stat per shard: damage shows now, not mid-epoch
        damage = shard_damage(root, s)
        if damage:
            raise DatasetError(f"{root}: shard {s.name} is {damage}; {REPAIR}")
    known = set(manifest.counts)
    if tasks is not None:
        unknown = sorted(set(tasks) - known)
        if unknown:
            raise ValueError(f"tasks {unknown} not in dataset {root} (has {sorted(known)})")
    wanted = None if tasks is None else set(tasks)
    entries = []
    for s in manifest.shards:
        for rec in s.trajectories:
            if wanted is not None and rec.task not in wanted:
                continue
            if split is not None and is_val(rec, val_fraction, split_seed) != (split == "val"):
                continue
            entries.append(_Entry(s.name, rec))
    # Seed-major order: independent of which generation worker happened to write which shard (so training is
    # reproducible across regenerations of the same dataset), and any prefix mixes the tasks evenly (the
    # data-size sweeps keep the first N trajectories).
    entries.sort(key=lambda e: (e.record.seed, e.record.task, e.shard, e.record.group))
    return entries, {s.name: (s.bytes, s.contents_digest()) for s in manifest.shards}


def sample_nbytes(sample: Sample) -> int:
    """Bytes of a sample's arrays: what keeping it in memory costs (strings and small objects aside)."""
    arrays = [sample.obs_crops, sample.obs_bboxes, sample.obs_mask, *sample.actions.values()]
    for a in sample.prompt_assets.values():
        arrays += [a.objects.crops, a.objects.bboxes, a.objects.mask]
    return sum(x.nbytes for x in arrays)


class TrajectoryDataset(Dataset):
    """Random access over the trajectories of a dataset folder, ordered by (seed, task).

    tasks: keep only these tasks. split: "train" / "val" keeps one side of the deterministic per-trajectory
    split (`is_val` with val_fraction and split_seed); None keeps all. cache_bytes: keep decoded samples in this
    process's memory up to that many bytes (first come, first kept), so later epochs skip the HDF5 read and
    decompression; scene_slots: name each prompt object's table slot, turns: each after-picture's turn (`read_sample`).
    A cached sample is returned itself, not a copy, which is safe because the training transforms and collate build
    new arrays rather than write into a sample's."""

    def __init__(
        self,
        root: str | os.PathLike,
        tasks: Sequence[str] | None = None,
        split: str | None = None,
        *,
        val_fraction: float = 0.05,
        split_seed: int = 0,
        load_frames: bool = False,
        cache_bytes: int = 0,
        scene_slots: bool = False,
        turns: bool = False,
    ) -> None:
        self.root = os.fspath(root)
        self.load_frames, self.scene_slots, self.turns = load_frames, scene_slots, turns
        self.entries, sizes = _entries(self.root, tasks, split, val_fraction, split_seed)
        self._files = _ShardFiles(self.root, sizes)
        self.cache_bytes, self.cached_bytes = cache_bytes, 0
        self._cache: dict[int, Sample] = {}

    def __len__(self) -> int:
        return len(self.entries)

    def record(self, index: int) -> TrajectoryRecord:
        return self.entries[index].record

    def __getitem__(self, index: int) -> Sample:
        hit = self._cache.get(index)
        if hit is not None:
            return hit
        e = self.entries[index]
        sample = read_sample(
            self._files.get(e.shard), e.shard, e.record.group, self.load_frames, self.scene_slots, self.turns
        )
        if self.cached_bytes < self.cache_bytes:
            size = sample_nbytes(sample)
            if self.cached_bytes + size <= self.cache_bytes:
                self._cache[index] = sample
                self.cached_bytes += size
        return sample

    def close(self) -> None:
        self._files.close()


def train_val_split(dataset: TrajectoryDataset, val_fraction: float, seed: int = 0) -> tuple[Subset, Subset]:
    """Split by trajectory identity (task + seed, or source), not by position: the same trajectory lands on the
    same side however the dataset is filtered or extended."""
    if not 0.0 <= val_fraction <= 1.0:
        raise ValueError(f"val_fraction must be in [0, 1], not {val_fraction}")
    val = [i for i, e in enumerate(dataset.entries) if is_val(e.record, val_fraction, seed)]
    val_set = set(val)
    train = [i for i in range(len(dataset)) if i not in val_set]
    return Subset(dataset, train), Subset(dataset, val)


def _dist_rank_world() -> tuple[int, int]:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


class StreamingTrajectoryDataset(IterableDataset):
    """Reads trajectories shard by shard (sequential I/O), split across DDP ranks and DataLoader workers.

    Each rank takes every world_size-th trajectory of the (optionally shuffled) order, truncated to the same
    count on every rank so DDP ranks run the same number of steps; each DataLoader worker then takes every
    num_workers-th of its rank's share. shuffle=True permutes shard order and order within shards from
    (seed, epoch); call `set_epoch` each epoch."""

    def __init__(
        self,
        root: str | os.PathLike,
        tasks: Sequence[str] | None = None,
        split: str | None = None,
        *,
        val_fraction: float = 0.05,
        split_seed: int = 0,
        shuffle: bool = False,
        seed: int = 0,
        rank: int | None = None,
        world_size: int | None = None,
        load_frames: bool = False,
    ) -> None:
        self.root = os.fspath(root)
        self.entries, sizes = _entries(self.root, tasks, split, val_fraction, split_seed)
        self._files = _ShardFiles(self.root, sizes)
        self.shuffle, self.seed, self.epoch, self.load_frames = shuffle, seed, 0, load_frames
        r, w = _dist_rank_world()
        self.rank = r if rank is None else rank
        self.world_size = w if world_size is None else world_size
        if not 0 <= self.rank < self.world_size:
            raise ValueError(f"rank {self.rank} outside world of size {self.world_size}")

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        """Trajectories this rank yields per epoch (across all its DataLoader workers)."""
        return len(self.entries) // self.world_size if self.world_size > 1 else len(self.entries)

    def _order(self) -> list[_Entry]:
        by_shard: dict[str, list[_Entry]] = {}
        for e in self.entries:
            by_shard.setdefault(e.shard, []).append(e)
        shards = list(by_shard)
        if self.shuffle:
            rng = random.Random(f"{self.seed}:{self.epoch}")
            rng.shuffle(shards)
            for s in shards:
                rng.shuffle(by_shard[s])
        return [e for s in shards for e in by_shard[s]]

    def __iter__(self) -> Iterator[Sample]:
        mine = self._order()[self.rank :: self.world_size][: len(self)]
        info = get_worker_info()
        if info is not None:
            mine = mine[info.id :: info.num_workers]
        for e in mine:
            yield read_sample(self._files.get(e.shard), e.shard, e.record.group, self.load_frames)
