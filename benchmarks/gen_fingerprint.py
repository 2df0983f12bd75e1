"""A fingerprint of what `midas data generate` writes, to show a speed change left the data bit-identical.

    python benchmarks/gen_fingerprint.py make OUT.json [--episodes-per-task 4] [--tasks train] [--workers 1] [--keep DIR]
    python benchmarks/gen_fingerprint.py compare A.json B.json

`make` generates a small folder with the real simulator and records, per trajectory (task, seed), the sha256 of
every dataset's values (dtype, shape and bytes as the reader gets them) and of every attribute, and separately the
sha256 of every stored chunk as it lies in the file (compressed bytes, h5py's `read_direct_chunk`) and each
dataset's filters and chunk shape. `compare` exits 0 when the values are identical and says whether the stored
bytes are too: an HDF5 filter or chunking change may alter those while the arrays read back stay the same. The
shard's `created` time and the manifest's times differ between any two runs and are left out."""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import h5py
import numpy as np

from benchmarks.common import add_episodes_per_task, add_tasks, comma_list
from midas.data.generate import generate
from midas.data.manifest import read_manifest

SKIP_ATTRS = {"created"}


def _attr(v) -> str:
    if isinstance(v, bytes):
        v = v.decode()
    if isinstance(v, np.ndarray):
        return hashlib.sha256(v.dtype.str.encode() + str(v.shape).encode() + v.tobytes()).hexdigest()
    return hashlib.sha256(repr(v).encode()).hexdigest()


def _chunks(ds: h5py.Dataset) -> str:
    h = hashlib.sha256()
    if ds.chunks is None:
        h.update(b"contiguous")
        return h.hexdigest()
    for i in range(ds.id.get_num_chunks()):
        info = ds.id.get_chunk_info(i)
        _, raw = ds.id.read_direct_chunk(info.chunk_offset)
        h.update(str(info.chunk_offset).encode() + raw)
    return h.hexdigest()


def fingerprint_group(g: h5py.Group) -> dict:
    values, stored = {}, {}

    def visit(name: str, obj) -> None:
        for k, v in obj.attrs.items():
            values[f"{name}@{k}"] = _attr(v)
        if isinstance(obj, h5py.Dataset):
            a = obj[()]
            values[name] = hashlib.sha256(a.dtype.str.encode() + str(a.shape).encode() + a.tobytes()).hexdigest()
            stored[name] = f"{obj.chunks}|{obj.compression}|{obj.compression_opts}|{obj.fletcher32}|{_chunks(obj)}"

    for k, v in g.attrs.items():
        values[f"@{k}"] = _attr(v)
    g.visititems(visit)
    return {"values": values, "stored": stored}


def fingerprint(root: str) -> dict:
    out = {}
    for shard in read_manifest(root).shards:
        with h5py.File(os.path.join(root, shard.name), "r") as f:
            for rec in shard.trajectories:
                out[f"{rec.task}/{rec.seed}"] = fingerprint_group(f[rec.group])
    return out


def make(args: argparse.Namespace) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or os.path.join(tmp, "data")
        tasks = None if args.tasks == "train" else comma_list(args.tasks)
        report = generate(root, "train", tasks, episodes_per_task=args.episodes_per_task, workers=args.workers)
        print(report, file=sys.stderr)
        fp = fingerprint(root)
    with open(args.out, "w") as fh:
        json.dump(fp, fh, indent=0, sort_keys=True)
    print(f"{args.out}: {len(fp)} trajectories")


def compare(args: argparse.Namespace) -> int:
    a, b = (json.load(open(p)) for p in (args.a, args.b))
    if sorted(a) != sorted(b):
        print(
            f"different trajectories: only in A {sorted(set(a) - set(b))[:10]}, only in B {sorted(set(b) - set(a))[:10]}"
        )
        return 1
    bad_values = [
        (t, k)
        for t in a
        for k in set(a[t]["values"]) | set(b[t]["values"])
        if a[t]["values"].get(k) != b[t]["values"].get(k)
    ]
    bad_stored = [
        (t, k)
        for t in a
        for k in set(a[t]["stored"]) | set(b[t]["stored"])
        if a[t]["stored"].get(k) != b[t]["stored"].get(k)
    ]
    n_values = sum(len(a[t]["values"]) for t in a)
    print(f"{len(a)} trajectories, {n_values} datasets and attributes")
    if bad_values:
        print(f"VALUES DIFFER in {len(bad_values)}: {bad_values[:10]}")
        return 1
    print("values: identical")
    print(
        "stored chunks: identical"
        if not bad_stored
        else f"stored chunks differ in {len(bad_stored)} (filters or chunking), e.g. {bad_stored[:3]}"
    )
    return 0


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("make")
    m.add_argument("out")
    add_episodes_per_task(m, 4)
    add_tasks(m, "train", "comma list of tasks, or train (the training tasks)")
    m.add_argument("--workers", type=int, default=1)
    m.add_argument("--keep", default=None, help="generate into this folder and keep it")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    return ap


def main() -> None:
    args = parser().parse_args()
    if args.cmd == "make":
        make(args)
    else:
        sys.exit(compare(args))


if __name__ == "__main__":
    main()
