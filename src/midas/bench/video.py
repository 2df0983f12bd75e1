"""Rollout pictures: front and top views with the multimodal prompt drawn beside them, written as GIF.

Researchers read a rollout against its prompt, so the prompt's images appear inline where the placeholders
stand, not as a separate legend."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

PANEL_W = 360
THUMB = 56
_PLACEHOLDER = re.compile(r"\{([^}]+)\}")


def _font(size: int = 13) -> ImageFont.ImageFont:
    try:
        import matplotlib

        path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
        return ImageFont.truetype(str(path), size)
    except (ImportError, OSError):
        return ImageFont.load_default()


def _thumbnail(asset: dict) -> Image.Image:
    """The top view of an asset (the object asset cropped to its object, the scene asset whole)."""
    rgb = np.asarray(asset["rgb"]["top"]).transpose(1, 2, 0)
    if asset.get("placeholder_type") == "object":
        ys, xs = np.nonzero(np.asarray(asset["segm"]["top"]) == 0)
        if ys.size:
            pad = 4
            rgb = rgb[max(ys.min() - pad, 0) : ys.max() + pad, max(xs.min() - pad, 0) : xs.max() + pad]
        img = Image.fromarray(np.ascontiguousarray(rgb))
        img.thumbnail((THUMB, THUMB))
        return img
    img = Image.fromarray(np.ascontiguousarray(rgb))
    img.thumbnail((THUMB * 2, THUMB))
    return img


def prompt_panel(prompt: str, assets: dict, height: int, width: int = PANEL_W) -> Image.Image:
    """Lay the prompt out word by word, with each placeholder replaced by its thumbnail."""
    panel = Image.new("RGB", (width, height), "white")
    draw = ImageDraw.Draw(panel)
    font = _font()
    x, y, line_h, margin = 8, 8, 18, 8
    tokens = [t for t in re.split(r"(\{[^}]+\}|\s+)", prompt) if t and not t.isspace()]
    for tok in tokens:
        m = _PLACEHOLDER.fullmatch(tok.rstrip(".,:;"))
        if m and m.group(1) in assets:
            img = _thumbnail(assets[m.group(1)])
            if x + img.width > width - margin:
                x, y = margin, y + line_h
            panel.paste(img, (x, y))
            x += img.width + 4
            line_h = max(line_h, img.height + 4)
            tail = tok[len(m.group(0)) :] if tok.startswith(m.group(0)) else ""
            if tail:
                draw.text((x, y), tail, fill="black", font=font)
                x += int(draw.textlength(tail, font=font)) + 4
            continue
        w = int(draw.textlength(tok, font=font))
        if x + w > width - margin:
            x, y, line_h = margin, y + line_h, 18
        draw.text((x, y), tok, fill="black", font=font)
        x += w + 5
    return panel


def compose_frame(obs: dict, panel: Image.Image, caption: str = "") -> np.ndarray:
    """One GIF frame: [front over top] | prompt panel, with an optional caption (step, success)."""
    front = np.asarray(obs["rgb"]["front"]).transpose(1, 2, 0)
    top = np.asarray(obs["rgb"]["top"]).transpose(1, 2, 0)
    views = np.concatenate([front, top], axis=0)
    canvas = Image.new("RGB", (views.shape[1] + panel.width, max(views.shape[0], panel.height)), "white")
    canvas.paste(Image.fromarray(np.ascontiguousarray(views)), (0, 0))
    canvas.paste(panel, (views.shape[1], 0))
    if caption:
        ImageDraw.Draw(canvas).text((views.shape[1] + 8, canvas.height - 20), caption, fill=(40, 40, 160), font=_font(12))
    return np.asarray(canvas)


def write_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float = 1.5) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path


def episode_gif(observations: Sequence[dict], prompt: str, assets: dict, path: str | Path, captions: Sequence[str] = ()) -> Path:
    panel = prompt_panel(prompt, assets, height=2 * np.asarray(observations[0]["rgb"]["front"]).shape[1])
    caps = list(captions) + [""] * (len(observations) - len(captions))
    return write_gif([compose_frame(o, panel, c) for o, c in zip(observations, caps)], path)
