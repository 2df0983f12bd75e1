"""Check a dataset folder before training: every shard present, of the listed size and checksum, and every
trajectory group readable with consistent shapes. Problems name the shard so a bad file can be regenerated.

Three depths, each including the one before: the schema checks (`checksums=False`: shards present, of the listed
size, holding the listed groups with the listed shapes), the shard sha256 against the manifest (the default of
`midas data validate` and of training's pre-check; the only check that sees a flipped byte in an HDF5
attribute such as a prompt, which has no checksum of its own), and `deep=True`, which also decodes every
dataset so gzip and the fletcher32 checksum of every chunk are verified (it also catches a shard whose manifest
sha256 was taken after the damage, e.g. one adopted by resume).

The schema check costs ~3.5 ms per trajectory in h5py calls (137.5 s for the long row's 39K-trajectory folder on the
2-core machine, against 4.8 s to hash its 5.4 GB from the page cache), and training repeats it at every start and
resume. So a shard that passes it is recorded in the folder's SCHEMA_RECORD, keyed by the digest of its manifest
entry (which holds the shard's sha256, size and trajectory list): a later check that has just verified the shard's
sha256 skips the schema check of a recorded entry, because the same bytes against the same entry give the same
answer. Without checksums (the bytes are not verified) and with deep=True (asked for everything) the record is not
consulted. Writing it is best effort: a read-only folder is checked in full every time, nothing else changes."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from dataclasses import dataclass

import h5py

from midas.data.format import (
    ACTION_DIMS,
    FORMAT_NAME,
    IMAGE_SHAPE,
    SCHEMA_VERSION,
    SHARD_RE,
    TMP_SUFFIX,
    DatasetError,
    ShardInfo,
)
from midas.data.manifest import REPAIR, read_manifest, shard_damage
from midas.data.objects import CROP_SIZE, VIEWS
from midas.files import sha256_file

SCHEMA_RECORD = "schema_checked.json"
# What `_check_group` checks; bump it when it checks more, so that entries recorded by an older check count for
# nothing (and are checked again).
SCHEMA_CHECK_VERSION = 1


@dataclass(frozen=True)
class Problem:
    """severity "error" makes `midas data validate` fail; "warning" (e.g. a leftover .tmp) does not."""

    shard: str | None
    message: str
    severity: str = "error"

    def __str__(self) -> str:
        where = f"shard {self.shard}: " if self.shard else ""
        return f"{self.severity}: {where}{self.message}"


def validate_dataset(root: str | os.PathLike, checksums: bool = True, deep: bool = False) -> list[Problem]:
    """All problems found (empty list = valid). checksums=False skips the sha256 pass (the schema check alone, of
    every shard); deep=True (implies checksums) decodes every dataset, verifying its fletcher32 chunk checksums.
    With checksums, the shards that pass are recorded (SCHEMA_RECORD) and, without deep, recorded ones skip the
    schema check."""
    checksums = checksums or deep
    root = os.fspath(root)
    try:
        manifest = read_manifest(root)
    except DatasetError as exc:
        return [Problem(None, str(exc))]
    problems: list[Problem] = []
    listed = {s.name for s in manifest.shards}
    for name in sorted(os.listdir(root)):
        if name.endswith(".h5" + TMP_SUFFIX):
            problems.append(Problem(name, "unfinished shard (interrupted run; resume deletes it)", "warning"))
        elif SHARD_RE.match(name) and name not in listed:
            problems.append(Problem(name, "shard not listed in the manifest (resume adopts it)", "warning"))
    recorded = _read_schema_record(root) if checksums and not deep else set()
    passed = set()
    for shard in manifest.shards:
        key = _entry_key(shard)
        found = _check_shard(root, shard, checksums, deep, skip_schema=key in recorded)
        problems.extend(found)
        if checksums and not found:
            passed.add(key)
    if checksums and passed != recorded:
        _write_schema_record(root, passed)
    return problems


def _entry_key(shard: ShardInfo) -> str:
    """The digest of a shard's manifest entry: it changes with the shard's bytes (their sha256) and with what the
    manifest says the shard holds, the two things the schema check compares."""
    return hashlib.sha256(json.dumps(shard.to_json(), sort_keys=True).encode()).hexdigest()


def _read_schema_record(root: str) -> set[str]:
    """The entry keys recorded as schema-checked; an absent, unreadable or outdated record is an empty one (it
    only saves time, so a damaged one costs a full check, never an error)."""
    try:
        with open(os.path.join(root, SCHEMA_RECORD)) as fh:
            d = json.load(fh)
        if d.get("check_version") != SCHEMA_CHECK_VERSION or d.get("schema_version") != SCHEMA_VERSION:
            return set()
        return {k for k in d["entries"] if isinstance(k, str)}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return set()


def _write_schema_record(root: str, keys: set[str]) -> None:
    """Replace the record with `keys` (the entries that passed this check), through a temporary file, so a reader
    sees the old or the new record; a folder that cannot be written keeps the old one."""
    body = {"check_version": SCHEMA_CHECK_VERSION, "schema_version": SCHEMA_VERSION, "entries": sorted(keys)}
    tmp = None
    try:
        with tempfile.NamedTemporaryFile("w", dir=root, prefix=f".{SCHEMA_RECORD}.", delete=False) as fh:
            tmp = fh.name
            json.dump(body, fh)
        os.replace(tmp, os.path.join(root, SCHEMA_RECORD))
    except OSError:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.remove(tmp)


def _check_shard(root: str, shard: ShardInfo, checksums: bool, deep: bool, skip_schema: bool) -> list[Problem]:
    path = os.path.join(root, shard.name)
    damage = shard_damage(root, shard)
    if damage:
        return [Problem(shard.name, f"{damage}; {REPAIR}")]
    if checksums and sha256_file(path) != shard.sha256:
        return [Problem(shard.name, f"sha256 does not match the manifest (corrupted); delete the shard, then {REPAIR}")]
    if skip_schema:
        return []
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT_NAME or f.attrs.get("schema_version") != SCHEMA_VERSION:
                return [Problem(shard.name, "not a shard of this format / schema version")]
            groups = sorted(k for k in f.keys())
            expected = [t.group for t in shard.trajectories]
            if groups != expected:
                return [
                    Problem(shard.name, f"holds groups {groups[:3]}... ({len(groups)}), manifest lists {len(expected)}")
                ]
            out = []
            for rec in shard.trajectories:
                msg = _check_group(f[rec.group], rec.task, rec.seed, rec.n_steps)
                if msg is None and deep:
                    msg = _decode_all(f[rec.group])
                if msg:
                    out.append(Problem(shard.name, f"{rec.group}: {msg}"))
            return out
    except (OSError, KeyError, ValueError, RuntimeError) as exc:
        return [Problem(shard.name, f"unreadable: {exc}")]


def _check_group(g: h5py.Group, task: str, seed: int, t: int) -> str | None:
    """Schema check from dataset shapes and attributes (no data decoded)."""
    if g.attrs.get("task") != task or int(g.attrs.get("seed", -1)) != seed or int(g.attrs.get("n_steps", -1)) != t:
        return "task / seed / n_steps differ from the manifest"
    json.loads(g.attrs["meta"])
    h, w = IMAGE_SHAPE
    n = g["obs/objects/obj_ids"].shape[0]
    want = {f"actions/{k}": (t, d) for k, d in ACTION_DIMS.items()}
    want.update(
        {
            "obs/ee": (t + 1,),
            "obs/objects/crops": (t + 1, n, len(VIEWS), 3, CROP_SIZE, CROP_SIZE),
            "obs/objects/bboxes": (t + 1, n, len(VIEWS), 4),
            "obs/objects/mask": (t + 1, n, len(VIEWS)),
        }
    )
    for v in VIEWS:
        want[f"obs/rgb/{v}"] = (t + 1, 3, h, w)
        want[f"obs/segm/{v}"] = (t + 1, h, w)
    for name, shape in want.items():
        if name not in g:
            return f"missing dataset {name}"
        if g[name].shape != shape:
            return f"{name} has shape {g[name].shape}, expected {shape}"
    slots = g["prompt_objects/crops"].shape[0]
    table = json.loads(g["prompt_objects"].attrs["assets"])
    if sorted(a["name"] for a in table) != sorted(g["prompt_assets"].keys()):
        return "prompt_objects asset table does not match the prompt_assets groups"
    if [a["start"] for a in table] != [0] + [a["stop"] for a in table[:-1]] or (table and table[-1]["stop"] != slots):
        return "prompt asset slot ranges do not tile prompt_objects"
    return None


def _decode_all(g: h5py.Group) -> str | None:
    """Read every dataset of a trajectory group: a failed gzip or fletcher32 check names the dataset."""
    names: list[str] = []
    g.visit(lambda n: names.append(n) if isinstance(g[n], h5py.Dataset) else None)
    for name in names:
        try:
            g[name][()]
        except OSError as exc:
            return f"dataset {name} does not decode (corrupted: {exc}); delete the shard, then {REPAIR}"
    return None
