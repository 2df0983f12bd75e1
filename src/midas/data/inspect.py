"""What `midas data info` and `midas data show` print and draw: a dataset's contents at a glance, and one
trajectory as a GIF (the prompt with its images above, front and top side by side, each action's pick and place
points marked) to check by eye that frames, prompt and actions belong together. The pictures are drawn by
`midas.bench.video`, so a stored demonstration looks like a recorded rollout."""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field

import h5py
from PIL import Image

from midas.bench.constants import SPATULA
from midas.bench.video import OBSERVATION_MS, action_marks, episode_frames, write_gif
from midas.contract import VIEWS
from midas.data.manifest import read_manifest
from midas.data.reader import FramedSample, TrajectoryDataset


@dataclass
class DatasetInfo:
    root: str
    origin: dict
    counts: dict[str, int]
    total: int
    n_shards: int
    bytes: int
    steps: dict[str, Counter] = field(default_factory=dict)  # task -> {n_steps: count}

    def __str__(self) -> str:
        mb = self.bytes / 1e6
        per = self.bytes / self.total / 1e3 if self.total else 0.0
        lines = [
            f"{self.root}: {self.total} trajectories in {self.n_shards} shards, {mb:.1f} MB "
            f"({per:.0f} kB / trajectory), origin {self.origin.get('kind')}"
        ]
        width = max((len(t) for t in self.counts), default=4)
        for task, n in self.counts.items():
            hist = " ".join(f"{k}:{v}" for k, v in sorted(self.steps[task].items()))
            lines.append(f"  {task:<{width}}  {n:>8}   steps {hist}")
        return "\n".join(lines)


def dataset_info(root: str | os.PathLike) -> DatasetInfo:
    """From the manifest alone (no shard is opened)."""
    m = read_manifest(root)
    steps: dict[str, Counter] = {}
    for s in m.shards:
        for t in s.trajectories:
            steps.setdefault(t.task, Counter())[t.n_steps] += 1
    return DatasetInfo(
        os.fspath(root), m.origin, m.counts, m.total, len(m.shards), sum(s.bytes for s in m.shards), steps
    )


def prompt_images(root: str | os.PathLike, shard: str, group: str) -> dict[str, dict]:
    """The prompt's full images as the env gives them (`rgb`/`segm` per view, `placeholder_type`): the reader
    leaves them out, since training reads only their object crops, but a person checks the prompt by its pictures."""
    with h5py.File(os.path.join(os.fspath(root), shard), "r") as f:
        stored = f[group].get("prompt_assets") or {}
        return {
            name: {
                "rgb": {v: a[f"rgb/{v}"][()] for v in a["rgb"]},
                "segm": {v: a[f"segm/{v}"][()] for v in a["segm"]},
                "placeholder_type": str(a.attrs.get("kind", "object")),
            }
            for name, a in stored.items()
        }


def render_frames(
    sample: FramedSample, assets: dict[str, dict], hold_ms: int = OBSERVATION_MS
) -> tuple[list[Image.Image], list[int]]:
    """GIF frames and durations: the prompt with its images above [front | top] of each observation, each step's
    pick and place points marked where the stored action puts them (on the table: the data keeps no heights)."""
    observations = [{v: sample.rgb[v][t] for v in VIEWS} for t in range(sample.n_steps + 1)]
    marks = [
        action_marks(sample.actions["pose0_position"][t], sample.actions["pose1_position"][t])
        for t in range(sample.n_steps)
    ]
    return episode_frames(
        observations,
        marks,
        [[] for _ in marks],
        sample.prompt,
        assets,
        f"{sample.task} seed {sample.seed} ({sample.partition})",
        "end of the demonstration",
        spatula=sample.ee == SPATULA,
        hold_ms=hold_ms,
    )


def show_trajectory(root: str | os.PathLike, index: int, out: str | os.PathLike, seconds_per_frame: float = 1.0) -> str:
    """Write trajectory `index` (TrajectoryDataset order) as an animated GIF; returns the path written."""
    ds = TrajectoryDataset(root, load_frames=True)
    if not 0 <= index < len(ds):
        raise IndexError(f"index {index} out of range: dataset has {len(ds)} trajectories")
    sample = ds[index]
    entry = ds.entries[index]
    ds.close()
    assert isinstance(sample, FramedSample)
    frames, durations = render_frames(
        sample, prompt_images(root, entry.shard, entry.record.group), int(seconds_per_frame * 1000)
    )
    return os.fspath(write_gif(frames, durations, out))
