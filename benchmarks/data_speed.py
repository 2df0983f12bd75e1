"""Data pipeline figures: reader throughput, bytes on disk vs the released VIMA layout, generation speed.

    python benchmarks/data_speed.py [--vima-sample DIR] [--copies 30] [--gen-episodes 10] [--json OUT]

Reader: the VIMA sample is converted and written `--copies` times (so there are enough trajectories to time),
then read in random order through a DataLoader with 0 and 2 workers. Size: our shard bytes per trajectory vs
the sum of the source files per trajectory folder. Generation: oracle episodes/s per worker with the real
simulator, skipped (and said so) when `midas.bench.env` is not usable."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import torch
from torch.utils.data import DataLoader, RandomSampler

from benchmarks.common import add_json
from midas.data.manifest import Manifest, write_manifest
from midas.data.reader import TrajectoryDataset
from midas.data.vima_import import convert, discover, import_vima
from midas.data.writer import ShardWriter


def _dir_bytes(path: str) -> int:
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, files in os.walk(path) for f in files)


def size_vs_vima(sample: str, tmp: str) -> dict:
    out = os.path.join(tmp, "imported")
    report = import_vima(sample, out)
    ours = sum(os.path.getsize(os.path.join(out, n)) for n in os.listdir(out) if n.endswith(".h5"))
    theirs = sum(_dir_bytes(os.path.join(sample, rel)) for rel in discover(sample))
    n = report.imported
    return {
        "trajectories": n,
        "ours_bytes_per_traj": ours / n,
        "vima_bytes_per_traj": theirs / n,
        "ratio_vima_over_ours": theirs / ours,
    }


def reader_speed(sample: str, tmp: str, copies: int) -> dict:
    root = os.path.join(tmp, "replicated")
    os.makedirs(root)
    episodes = [convert(sample, rel) for rel in discover(sample)]
    m, k, writer = Manifest({"kind": "benchmark"}), 0, None
    for c in range(copies):
        for ep in episodes:
            if writer is None:
                writer = ShardWriter(os.path.join(root, f"shard-000-{k:05d}.h5"), 64)
                k += 1
            ep.seed = c
            writer.add(ep)
            if writer.full:
                m.shards.append(writer.close())
                writer = None
    if writer is not None:
        m.shards.append(writer.close())
    write_manifest(root, m)
    ds = TrajectoryDataset(root)
    out = {"trajectories": len(ds)}
    for workers in (0, 2):
        loader = DataLoader(
            ds,
            batch_size=None,
            num_workers=workers,
            sampler=RandomSampler(ds, generator=torch.Generator().manual_seed(0)),
        )
        next(iter(loader))  # worker start-up is not what we measure
        t0 = time.perf_counter()
        n = sum(1 for _ in loader)
        out[f"samples_per_s_{workers}_workers"] = n / (time.perf_counter() - t0)
    return out


def generation_speed(tmp: str, episodes: int, tasks: list[str]) -> dict:
    try:
        import midas.bench.env  # noqa: F401
        from midas.data.generate import generate
    except Exception as exc:  # the simulator is not importable in this checkout
        return {"skipped": f"{type(exc).__name__}: {exc}"}
    out: dict = {"tasks": tasks}
    for workers in (1, 2):
        try:
            r = generate(os.path.join(tmp, f"gen{workers}"), tasks=tasks, episodes_per_task=episodes, workers=workers)
        except Exception as exc:
            return {**out, "skipped": f"{type(exc).__name__}: {str(exc)[-300:]}"}
        out[f"{workers}_workers"] = {
            "episodes": r.generated,
            "failed_attempts": r.failed_attempts,
            "seconds": r.seconds,
            "episodes_per_s": r.generated / r.seconds,
            "per_worker_episodes_per_s": r.per_worker_episodes_per_s,
        }
    return out


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vima-sample", default="/work/shared/vima-data-sample")
    ap.add_argument("--copies", type=int, default=30)
    ap.add_argument("--gen-episodes", type=int, default=10, help="per task; 0 skips generation")
    ap.add_argument("--gen-tasks", default="visual_manipulation,rotate,rearrange,sweep_without_exceeding")
    add_json(ap)
    return ap


def main() -> None:
    args = parser().parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        res = {"size": size_vs_vima(args.vima_sample, tmp), "reader": reader_speed(args.vima_sample, tmp, args.copies)}
        if args.gen_episodes:
            res["generation"] = generation_speed(tmp, args.gen_episodes, args.gen_tasks.split(","))
    text = json.dumps(res, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(text)


if __name__ == "__main__":
    main()
