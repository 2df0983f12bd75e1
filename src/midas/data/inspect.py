"""What `midas data info` and `midas data show` print and draw: a dataset's contents at a glance, and one
trajectory as a GIF (front and top side by side, the prompt above) to check by eye that frames, prompt and
actions belong together."""

from __future__ import annotations

import os
import textwrap
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from PIL import Image, ImageDraw, ImageFont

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
        lines = [f"{self.root}: {self.total} trajectories in {self.n_shards} shards, {mb:.1f} MB "
                 f"({per:.0f} kB / trajectory), origin {self.origin.get('kind')}"]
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
    return DatasetInfo(os.fspath(root), m.origin, m.counts, m.total, len(m.shards), sum(s.bytes for s in m.shards),
                       steps)


def render_frames(sample: FramedSample, width: int = 512) -> list[Image.Image]:
    """One image per observation: a text band with task, step and wrapped prompt over [front | top]."""
    font = ImageFont.load_default()
    chars = max(20, width // 7)
    header = [f"{sample.task}  seed {sample.seed}"] + textwrap.wrap(sample.prompt, chars)
    band = 14 * (len(header) + 1) + 6
    frames = []
    for t in range(sample.n_steps + 1):
        row = np.concatenate([sample.rgb["front"][t], sample.rgb["top"][t]], axis=2).transpose(1, 2, 0)
        canvas = Image.new("RGB", (row.shape[1], row.shape[0] + band), "white")
        canvas.paste(Image.fromarray(row), (0, band))
        draw = ImageDraw.Draw(canvas)
        for i, line in enumerate(header + [f"observation {t}/{sample.n_steps}   front | top"]):
            draw.text((4, 3 + 14 * i), line, fill="black", font=font)
        frames.append(canvas)
    return frames


def show_trajectory(root: str | os.PathLike, index: int, out: str | os.PathLike, seconds_per_frame: float = 1.0) -> str:
    """Write trajectory `index` (TrajectoryDataset order) as an animated GIF; returns the path written."""
    ds = TrajectoryDataset(root, load_frames=True)
    if not 0 <= index < len(ds):
        raise IndexError(f"index {index} out of range: dataset has {len(ds)} trajectories")
    sample = ds[index]
    ds.close()
    assert isinstance(sample, FramedSample)
    frames = render_frames(sample)
    out = os.fspath(out)
    frames[0].save(out, save_all=True, append_images=frames[1:], duration=int(seconds_per_frame * 1000), loop=0)
    return out
