"""The on-disk trajectory format: names, shapes and the raw `Episode` the writers accept.

One dataset folder = `manifest.json` + shard files `shard-<worker>-<k>.h5`, one HDF5 group `traj_XXXXXX` per
trajectory. Full frames are kept (for video and re-extraction) but the policy reads only the object-centric
view stored next to them, so training never decodes an image. docs/data.md lists every dataset and attribute;
this module is the single place the names are spelled."""

from __future__ import annotations

import enum
import functools
import hashlib
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import PurePath
from typing import Any

import numpy as np

from midas.contract import ACTION_KEYS, IMAGE_SHAPE, VIEWS
from midas.errors import DamagedError

SCHEMA_VERSION = 1
FORMAT_NAME = "midas-trajectories"
MANIFEST_NAME = "manifest.json"
ACTION_DIMS = {"pose0_position": 2, "pose0_rotation": 4, "pose1_position": 2, "pose1_rotation": 4}
COMPRESSION = "gzip"
# zlib 1-3 match fast (deflate_fast), 4 and up lazily: 3 writes an oracle episode's datasets a third faster than 4
# (20 against 30 ms, 32 episodes of T1/T4/T12/T9) for shards 12% larger (55 against 49 kB per trajectory). Shards
# written at 4 (before issue 39) read back the same arrays; only their compressed bytes differ.
COMPRESSION_LEVEL = 3

SHARD_RE = re.compile(r"^shard-(\d+)-(\d+)\.h5$")
TMP_SUFFIX = ".tmp"


def shard_name(worker: int, k: int) -> str:
    return f"shard-{worker:03d}-{k:05d}.h5"


def group_name(i: int) -> str:
    return f"traj_{i:06d}"


class DatasetError(DamagedError, RuntimeError):
    """A dataset folder or shard is missing, truncated, corrupted or of another schema; the message names it.
    Exit code 3 (midas.errors)."""


@dataclass
class Episode:
    """One episode exactly as the env (or the VIMA importer) produced it, before any reduction.

    observations: T+1 dicts {"rgb": {view: (3,128,256) u8}, "segm": {view: (128,256) u8}, "ee": int}
    actions:      T dicts with the four ACTION_KEYS, positions (2,) and rotations (4,)
    source:       where an imported episode came from (`<task>/<index>` of the VIMA layout), "" when generated
    """

    prompt: str
    prompt_assets: dict
    meta_info: dict
    observations: list[dict]
    actions: list[dict]
    success: bool
    task: str
    partition: str
    seed: int
    source: str = ""


@dataclass
class TrajectoryRecord:
    """What the manifest knows about one trajectory without opening its shard."""

    group: str
    task: str
    seed: int
    n_steps: int
    source: str = ""


@dataclass
class ShardInfo:
    """A finished shard: its name (relative to the dataset folder), size, checksum and contents."""

    name: str
    n_trajectories: int
    bytes: int
    sha256: str
    trajectories: list[TrajectoryRecord] = field(default_factory=list)

    def to_json(self) -> dict:
        """Columnar per-trajectory fields keep a 650K-trajectory manifest in the tens of MB."""
        out: dict[str, Any] = {
            "name": self.name,
            "n_trajectories": self.n_trajectories,
            "bytes": self.bytes,
            "sha256": self.sha256,
            "task": [t.task for t in self.trajectories],
            "seed": [t.seed for t in self.trajectories],
            "n_steps": [t.n_steps for t in self.trajectories],
        }
        if any(t.source for t in self.trajectories):
            out["source"] = [t.source for t in self.trajectories]
        return out

    def contents_digest(self) -> str:
        """The sha256 of what the shard holds (its trajectories' tasks, seeds, steps, sources), without its name,
        size or checksum: equal for a manifest entry and the shard's own `index` attribute unless one of them was
        edited, so a reader can check a shard against its entry with one attribute read per file."""
        body = {k: v for k, v in self.to_json().items() if k not in ("name", "bytes", "sha256")}
        return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()

    @staticmethod
    def from_json(d: Mapping) -> ShardInfo:
        n = int(d["n_trajectories"])
        tasks, seeds, steps = list(d["task"]), list(d["seed"]), list(d["n_steps"])
        sources = list(d.get("source") or [""] * n)
        if not len(tasks) == len(seeds) == len(steps) == len(sources) == n:
            raise DatasetError(f"manifest entry for {d.get('name')!r}: per-trajectory columns do not have {n} rows")
        recs = [
            TrajectoryRecord(group_name(i), str(tasks[i]), int(seeds[i]), int(steps[i]), str(sources[i]))
            for i in range(n)
        ]
        return ShardInfo(str(d["name"]), n, int(d["bytes"]), str(d["sha256"]), recs)


def json_safe(obj: Any) -> Any:
    """Reduce env / pickle structures to JSON: dict keys become strings, arrays lists, enums their value,
    callables their qualified name, unknown objects their str(). Used for meta_info, whose obj_id_to_info
    carries functools.partial and enum values that nothing downstream should depend on (VIMA issue #26)."""
    from midas.data.safe_pickle import Placeholder, to_plain

    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else str(obj)
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, enum.Enum):
        value = json_safe(obj.value)
        return value if isinstance(value, (int, float, str)) else obj.name
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, Placeholder) or (isinstance(obj, type) and issubclass(obj, Placeholder)):
        return json_safe(to_plain(obj))
    if isinstance(obj, functools.partial):
        return {"callable": _qualname(obj.func), "args": json_safe(obj.args), "kwargs": json_safe(obj.keywords)}
    if isinstance(obj, PurePath):
        return str(obj)
    if isinstance(obj, bytes):
        return obj.decode("utf-8", "replace")
    if callable(obj):
        return _qualname(obj)
    return str(obj)


def _qualname(fn: Any) -> str:
    return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', getattr(fn, '__name__', repr(fn)))}"


def dumps_json(obj: Any) -> str:
    return json.dumps(json_safe(obj), allow_nan=False)


def _check_array(where: str, arr: Any, shape: Sequence[int], dtype: np.dtype | type | None = None) -> np.ndarray:
    a = np.asarray(arr)
    if tuple(a.shape) != tuple(shape):
        raise ValueError(f"{where}: shape {tuple(a.shape)}, expected {tuple(shape)}")
    if dtype is not None and a.dtype != np.dtype(dtype):
        raise ValueError(f"{where}: dtype {a.dtype}, expected {np.dtype(dtype)}")
    return a


def check_episode(ep: Episode) -> None:
    """Raise ValueError naming the first field that does not match the format, before anything is written."""
    h, w = IMAGE_SHAPE
    if not isinstance(ep.prompt, str) or not ep.prompt:
        raise ValueError("episode.prompt must be a non-empty string")
    if not ep.task or not isinstance(ep.task, str):
        raise ValueError("episode.task must be a non-empty string")
    n_act = len(ep.actions)
    if n_act < 1:
        raise ValueError("episode has no actions")
    if len(ep.observations) != n_act + 1:
        raise ValueError(f"episode has {len(ep.observations)} observations for {n_act} actions (expected T+1)")
    for t, obs in enumerate(ep.observations):
        for view in VIEWS:
            _check_array(f"observations[{t}].rgb.{view}", obs["rgb"][view], (3, h, w), np.uint8)
            _check_array(f"observations[{t}].segm.{view}", obs["segm"][view], (h, w), np.uint8)
        if int(obs["ee"]) not in (0, 1):
            raise ValueError(f"observations[{t}].ee = {obs['ee']!r}, expected 0 (suction) or 1 (spatula)")
    for t, act in enumerate(ep.actions):
        for key in ACTION_KEYS:
            if key not in act:
                raise ValueError(f"actions[{t}] lacks {key!r}")
            a = np.asarray(act[key], dtype=np.float32).reshape(-1)
            if a.shape != (ACTION_DIMS[key],) or not np.all(np.isfinite(a)):
                raise ValueError(f"actions[{t}].{key} = {act[key]!r}, expected {ACTION_DIMS[key]} finite numbers")
    info = ep.meta_info.get("obj_id_to_info")
    if not isinstance(info, Mapping):
        raise ValueError("meta_info['obj_id_to_info'] must be a mapping of object id -> info")
    for name, asset in ep.prompt_assets.items():
        if f"{{{name}}}" not in ep.prompt:
            raise ValueError(f"prompt asset {name!r} does not appear as {{{name}}} in the prompt")
        kind = asset.get("placeholder_type", "object")
        if kind not in ("object", "scene"):
            raise ValueError(f"prompt asset {name!r}: placeholder_type {kind!r}")
        for view in VIEWS:
            _check_array(f"prompt_assets.{name}.rgb.{view}", asset["rgb"][view], (3, h, w), np.uint8)
            _check_array(f"prompt_assets.{name}.segm.{view}", asset["segm"][view], (h, w), np.uint8)


def fsync_dir(path: str) -> None:
    """Persist a rename: the directory entry must reach the disk, not only the file contents."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
