"""`midas bench gallery`: one HTML page, an oracle episode of every task at every level it is evaluated at.

A reviewer checks a benchmark clone by eye: does the prompt read right, do its images show what the words say,
does the oracle's last frame show the goal? So every row has the prompt with its images inline, the first and
last front/top frames, and the outcome. Images are embedded as base64 PNG, so the page is one portable file. Importing this module is cheap (no
pybullet): the CLI registers the verb at start-up."""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image

from midas.bench.prompts import PLACEHOLDER_RE

EVAL_LEVELS = ("L1", "L2", "L3", "L4")


def gallery_runs(tasks: Sequence[str] | None = None) -> list[tuple[str, str, str]]:
    """(task, partition, label) for every task at every level it belongs to, then the "new" suite (run at L4)."""
    from midas.bench.partitions import LEVEL_TASKS, SUITE_PARTITION, SUITES

    runs = [(t, level, level) for level in EVAL_LEVELS for t in LEVEL_TASKS[level]]
    runs += [(t, SUITE_PARTITION["new"], "new") for t in SUITES["new"]]
    if tasks:
        runs = [r for r in runs if r[0] in tasks]
    order = {t: i for i, t in enumerate(dict.fromkeys(r[0] for r in runs))}
    return sorted(runs, key=lambda r: order[r[0]])


def _png(rgb_chw: np.ndarray, height: int | None = None) -> str:
    img = Image.fromarray(np.ascontiguousarray(np.asarray(rgb_chw).transpose(1, 2, 0)))
    if height:
        img = img.resize((max(1, img.width * height // img.height), height))
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return f'<img src="data:image/png;base64,{base64.b64encode(buf.getvalue()).decode()}">'


def _prompt_html(prompt: str, assets: dict) -> str:
    """The prompt text with each placeholder replaced by its asset's top view ."""
    out, pos = [], 0
    for m in PLACEHOLDER_RE.finditer(prompt):
        out.append(html.escape(prompt[pos : m.start()]))
        asset = assets.get(m.group(1))
        if asset is None:
            out.append(f'<b class="missing">{html.escape(m.group(0))}</b>')
        else:
            kind = asset.get("placeholder_type", "?")
            title = f"{html.escape(m.group(1))} ({kind})"
            out.append(f'<span class="ph {kind}" title="{title}">{_png(asset["rgb"]["top"], 48)}</span>')
        pos = m.end()
    out.append(html.escape(prompt[pos:]))
    return "".join(out)


_STYLE = """
body { font-family: sans-serif; margin: 1.5em; } h2 { margin-top: 1.6em; }
table { border-collapse: collapse; } td, th { border: 1px solid #ccc; padding: 4px 6px; vertical-align: top; }
.ph img { vertical-align: middle; border: 1px solid #888; margin: 0 2px; } .scene img { border-color: #36c; }
.ok { color: #080; font-weight: bold; } .bad { color: #c00; font-weight: bold; } .missing { color: #c00; }
.frames img { margin-right: 3px; } .prompt { max-width: 34em; line-height: 3.2em; }
"""


def build_gallery(out: Path, seed: int | None = None, tasks: Sequence[str] | None = None) -> Path:
    """Write `out/index.html` (one oracle episode per task and level, all with `seed`, by default the first
    evaluation seed) and return its path."""
    from midas.bench.env import MidasEnv
    from midas.bench.runner import run_episode
    from midas.contract import EVAL_SEED_BASE

    seed = EVAL_SEED_BASE if seed is None else seed

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sections: dict[str, list[str]] = {}
    for task, partition, label in gallery_runs(tasks):
        env = MidasEnv(task, partition)
        try:
            result, frames = run_episode(env, seed, record=True)
            prompt, assets = env.prompt, env.prompt_assets
        finally:
            env.close()
        first, last = frames[0], frames[-1]
        shots = "".join(_png(f["rgb"][v], 96) for f in (first, last) for v in ("front", "top"))
        outcome = "success" if result.success else result.reason
        row = (
            f"<tr><td>{label}</td><td class='prompt'>{_prompt_html(prompt, assets)}</td>"
            f"<td class='frames'>{shots}</td><td class='{'ok' if result.success else 'bad'}'>{html.escape(outcome)}"
            f"<br>{result.steps} steps<br>seed {seed}</td></tr>"
        )
        sections.setdefault(task, []).append(row)
    body = [
        f"<h1>midas bench gallery</h1><p>Oracle episodes, seed {seed}. Frames: first front, first top, last "
        "front, last top. Prompt images show the top view; scene images have blue borders.</p>"
    ]
    for task, rows in sections.items():
        body.append(
            f"<h2>{html.escape(task)}</h2><table><tr><th>level</th><th>prompt</th><th>frames</th>"
            "<th>outcome</th></tr>" + "".join(rows) + "</table>"
        )
    page = out / "index.html"
    page.write_text(
        f"<!doctype html><meta charset='utf-8'><title>midas bench gallery</title><style>{_STYLE}</style>"
        + "\n".join(body)
        + "\n"
    )
    return page
