"""`manifest.json`: the dataset's table of contents, written last and atomically.

Readers build their index from it without opening a shard, validation checks every shard against its size
and sha256, and resume uses it to know which seeds (or source trajectories) are done. Each shard also carries
its own index (root attribute `index`), so a shard that was published but not yet listed when a run died can
be adopted instead of regenerated."""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import h5py

from midas.data.format import (
    FORMAT_NAME,
    MANIFEST_NAME,
    SCHEMA_VERSION,
    SHARD_RE,
    TMP_SUFFIX,
    DatasetError,
    ShardInfo,
    fsync_dir,
)
from midas.files import sha256_file


@dataclass
class Manifest:
    """origin: how the data was made, e.g. {"kind": "generate", "partition": "train", ...} or
    {"kind": "import-vima", "src": "/abs/path"}; resume refuses to mix origins."""

    origin: dict[str, Any]
    shards: list[ShardInfo] = field(default_factory=list)
    created: str = field(default_factory=lambda: time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    # task -> seeds of generated trajectories whose shard was found damaged and dropped (`drop_damaged`): kept
    # in the manifest until generation has made them again, so a repair interrupted by a crash still restores
    # exactly those seeds instead of new ones.
    lost: dict[str, list[int]] = field(default_factory=dict)

    @property
    def counts(self) -> dict[str, int]:
        c: Counter[str] = Counter()
        for s in self.shards:
            c.update(t.task for t in s.trajectories)
        return dict(sorted(c.items()))

    @property
    def total(self) -> int:
        return sum(s.n_trajectories for s in self.shards)

    def to_json(self) -> dict[str, Any]:
        counts = self.counts
        return {
            "format": FORMAT_NAME,
            "schema_version": SCHEMA_VERSION,
            "created": self.created,
            "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "origin": self.origin,
            "tasks": list(counts),
            "counts": counts,
            "total": self.total,
            "shards": [s.to_json() for s in self.shards],
            **({"lost": self.lost} if self.lost else {}),
        }


def manifest_path(root: str | os.PathLike) -> str:
    return os.path.join(os.fspath(root), MANIFEST_NAME)


def write_manifest(root: str | os.PathLike, manifest: Manifest) -> None:
    """Temp file + fsync + os.replace: a reader sees the old or the new manifest, never half of one."""
    path = manifest_path(root)
    tmp = path + TMP_SUFFIX
    with open(tmp, "w") as fh:
        json.dump(manifest.to_json(), fh, separators=(",", ":"))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    fsync_dir(os.fspath(root))


def read_manifest(root: str | os.PathLike) -> Manifest:
    path = manifest_path(root)
    try:
        with open(path) as fh:
            d = json.load(fh)
    except FileNotFoundError:
        raise DatasetError(f"{path}: no manifest (not a dataset folder, or nothing was completed yet)") from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: unreadable manifest: {exc}") from exc
    if not isinstance(d, dict) or d.get("format") != FORMAT_NAME:
        raise DatasetError(f"{path}: not a {FORMAT_NAME} manifest")
    if d.get("schema_version") != SCHEMA_VERSION:
        raise DatasetError(f"{path}: schema_version {d.get('schema_version')!r}, this code reads {SCHEMA_VERSION}")
    try:
        shards = [ShardInfo.from_json(s) for s in d["shards"]]
        lost = {str(k): [int(x) for x in v] for k, v in (d.get("lost") or {}).items()}
        return Manifest(origin=dict(d["origin"]), shards=shards, created=str(d["created"]), lost=lost)
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: malformed manifest: {exc!r}") from exc


def shard_index(path: str) -> ShardInfo:
    """Read a published shard's own index (no checksum); raises DatasetError naming the shard if unreadable."""
    try:
        with h5py.File(path, "r") as f:
            index = json.loads(f.attrs["index"])
    except (OSError, KeyError, ValueError) as exc:
        raise DatasetError(f"shard {os.path.basename(path)}: cannot read its index: {exc}") from exc
    index.update(name=os.path.basename(path), bytes=os.path.getsize(path), sha256=sha256_file(path))
    return ShardInfo.from_json(index)


def reconcile(root: str, manifest: Manifest, log: Any = print) -> Manifest:
    """Bring the manifest in line with the folder after an interruption.

    Deletes stray `*.h5.tmp` (unfinished shards: their trajectories will be produced again), adopts published
    shards missing from the manifest (a run can die between rename and manifest update) and deletes published
    shards that cannot be read. Listed shards are left alone; `validate_dataset` checks them."""
    listed = {s.name for s in manifest.shards}
    changed = False
    for name in sorted(os.listdir(root)):
        path = os.path.join(root, name)
        if name.endswith(".h5" + TMP_SUFFIX) and SHARD_RE.match(name[: -len(TMP_SUFFIX)]):
            log(f"resume: deleting unfinished shard {name}")
            with contextlib.suppress(FileNotFoundError):  # a straggler of the killed run dropped it first
                os.remove(path)
        elif SHARD_RE.match(name) and name not in listed:
            try:
                info = shard_index(path)
            except DatasetError as exc:
                log(f"resume: deleting unreadable unlisted shard {name} ({exc})")
                os.remove(path)
                continue
            log(f"resume: adopting published but unlisted shard {name} ({info.n_trajectories} trajectories)")
            manifest.shards.append(info)
            changed = True
    if changed:
        manifest.shards.sort(key=lambda s: s.name)
        write_manifest(root, manifest)
    return manifest


# How to repair any damaged shard: generation (and import) drop damaged shards and make their trajectories again.
REPAIR = "rerun the `midas data generate` (or `import-vima`) that made the folder to make its trajectories again"


def shard_damage(root: str, shard: ShardInfo) -> str | None:
    """Why a listed shard cannot be used, from the cheap checks (present, of the listed size), or None. One stat
    per shard, so every writer and reader can afford it for the whole dataset; a flipped byte needs the sha256
    (`midas data validate`)."""
    try:
        size = os.path.getsize(os.path.join(root, shard.name))
    except FileNotFoundError:
        return "missing"
    if size != shard.bytes:
        return f"{size} bytes on disk, manifest says {shard.bytes} (truncated or replaced)"
    return None


def drop_damaged(root: str, manifest: Manifest, log: Any = print) -> list[str]:
    """Take the listed shards that fail `shard_damage` out of the manifest, delete what is left of them and
    record their trajectories' seeds in `manifest.lost`, so that the rerun of the same generate (or import)
    makes exactly them again. Returns one line per dropped shard; the caller writes the manifest."""
    dropped, kept = [], []
    for shard in manifest.shards:
        why = shard_damage(root, shard)
        if why is None:
            kept.append(shard)
            continue
        path = os.path.join(root, shard.name)
        if os.path.exists(path):
            os.remove(path)
        for t in shard.trajectories:
            manifest.lost.setdefault(t.task, []).append(t.seed)
        line = f"shard {shard.name} is {why}: its {shard.n_trajectories} trajectories are made again"
        log(f"repair: {line}")
        dropped.append(line)
    manifest.shards = kept
    return dropped
