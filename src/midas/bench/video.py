"""Rollout pictures: GIFs that show each action while it happens, where it picked and placed, and the prompt.

A person judging a rollout wants to see the motion, not only the scene before and after each action, and to see
where the policy aimed. So `Recorder` renders a few frames while each action runs (through `World.frame_hook`, and
only for an episode being recorded, so evaluation without video renders nothing extra), and every frame of a step
marks its pick point (circle) and place point (cross) in both views. The prompt is drawn above the views with its
images inline where the placeholders stand, each on a grey tile with an outline so white objects and the white
frames of containers stand out from the page."""

from __future__ import annotations

import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from midas.bench import camera as cam
from midas.bench.constants import IMAGE_HEIGHT, IMAGE_WIDTH, SPATULA
from midas.bench.prompts import PLACEHOLDER_RE
from midas.contract import VIEWS

MOTION_EVERY = 5  # sim steps between frames rendered during an action: ~11 per pick-and-place, ~30 per push
OBSERVATION_MS, MOTION_MS, LAST_MS = 900, 60, 2500  # what the policy saw is held; the motion plays as a clip
THUMB = 72  # object thumbnails, px on their longer side
SCENE_THUMB = (192, 96)  # scene thumbnails (a whole workspace, 2:1): larger, their objects are small
MARGIN = 6
LABEL_H = 18
SCALE = 2  # views are drawn at twice the observation size: 128 x 256 is too small to judge a placement by eye
VIEW_W, VIEW_H = SCALE * IMAGE_WIDTH, SCALE * IMAGE_HEIGHT
FRAME_W = 3 * MARGIN + 2 * VIEW_W  # front | top side by side
TILE_GREY = (150, 150, 150)  # behind object thumbnails: neither white (white objects) nor NEUTRAL_GREY (novel ones)
OUTLINE = (70, 70, 70)
PICK_RGB = (255, 200, 0)
PLACE_RGB = (0, 225, 255)
TEXT_RGB = (20, 20, 20)
CAPTION_RGB = (40, 40, 160)

Pixel = tuple[float, float]  # (row, col)
Marks = dict[str, tuple[Pixel, Pixel]]  # view -> (pick pixel, place pixel)


def _font(size: int = 13, bold: bool = False) -> ImageFont.ImageFont:
    try:
        import matplotlib

        name = "DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf"
        return ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / name), size)
    except (ImportError, OSError):
        return ImageFont.load_default()


def action_marks(pose0_xy: Sequence[float], pose1_xy: Sequence[float], z0: float = 0.0, z1: float = 0.0) -> Marks:
    """The pixels of an action's pick (pose0) and place (pose1) points in every view; `z0`/`z1` are the heights of
    the surfaces there (a pick on a tall block is drawn on its top face in the front view, not on the table)."""
    return {
        v: (
            cam.project(cam.CAMERAS[v], (float(pose0_xy[0]), float(pose0_xy[1]), z0)),
            cam.project(cam.CAMERAS[v], (float(pose1_xy[0]), float(pose1_xy[1]), z1)),
        )
        for v in VIEWS
    }


def _outlined(img: Image.Image) -> Image.Image:
    out = Image.new("RGB", (img.width + 2, img.height + 2), OUTLINE)
    out.paste(img, (1, 1))
    return out


def thumbnail(asset: dict) -> Image.Image:
    """The top view of a prompt asset, outlined: an object asset cropped to its object on a grey tile (the studio
    background is white, which hides white objects), a scene asset whole."""
    rgb = np.asarray(asset["rgb"]["top"]).transpose(1, 2, 0)
    if asset.get("placeholder_type", "object") != "object":
        return _outlined(Image.fromarray(np.ascontiguousarray(rgb)).resize(SCENE_THUMB, Image.Resampling.BILINEAR))
    segm = np.asarray(asset["segm"]["top"])
    ys, xs = np.nonzero(segm == 0)
    rgb = np.where((segm == 0)[..., None], rgb, np.asarray(TILE_GREY, np.uint8))
    if ys.size:
        pad = 4
        rgb = rgb[max(ys.min() - pad, 0) : ys.max() + pad + 1, max(xs.min() - pad, 0) : xs.max() + pad + 1]
    img = Image.fromarray(np.ascontiguousarray(rgb))
    k = THUMB / max(img.size)  # small objects are enlarged too: a 20-pixel crop says little at its own size
    size = (max(1, round(k * img.width)), max(1, round(k * img.height)))
    return _outlined(img.resize(size, Image.Resampling.BILINEAR))


def prompt_strip(prompt: str, assets: Mapping[str, dict], width: int = FRAME_W) -> Image.Image:
    """The prompt laid out word by word across `width`, each placeholder replaced by its thumbnail, as tall as it
    needs: researchers read a rollout against its prompt, so the images stand where the words refer to them."""
    font = _font(16)
    measure = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    text_h = 20
    items: list[str | Image.Image] = []
    for tok in (t for t in re.split(r"(\{[^}]+\}|\s+)", prompt) if t and not t.isspace()):
        m = PLACEHOLDER_RE.match(tok)
        if m and m.group(1) in assets:
            items.append(thumbnail(assets[m.group(1)]))
            if tok[m.end() :]:
                items.append(tok[m.end() :])
        else:
            items.append(tok)
    lines: list[list[tuple[int, str | Image.Image]]] = [[]]
    x = MARGIN
    for item in items:
        w = item.width if isinstance(item, Image.Image) else int(measure.textlength(item, font=font))
        if x + w > width - MARGIN and lines[-1]:
            lines.append([])
            x = MARGIN
        lines[-1].append((x, item))
        x += w + (3 if isinstance(item, Image.Image) else 5)
    heights = [
        max((i.height if isinstance(i, Image.Image) else text_h for _, i in line), default=text_h) for line in lines
    ]
    strip = Image.new("RGB", (width, sum(heights) + 3 * (len(lines) - 1) + 2 * MARGIN), "white")
    draw = ImageDraw.Draw(strip)
    y = MARGIN
    for line, h in zip(lines, heights):
        for x, item in line:
            if isinstance(item, Image.Image):
                strip.paste(item, (x, y + (h - item.height) // 2))
            else:
                draw.text((x, y + (h - text_h) // 2), item, fill=TEXT_RGB, font=font)
        y += h + 3
    return strip


def _circle(draw: ImageDraw.ImageDraw, y: float, x: float, r: int = 6) -> None:
    """The pick mark: a coloured ring edged in black inside and out, so it shows on the dark plate and on objects
    of its own colour alike."""
    draw.ellipse((x - r - 2, y - r - 2, x + r + 2, y + r + 2), outline=TEXT_RGB, width=6)
    draw.ellipse((x - r, y - r, x + r, y + r), outline=PICK_RGB, width=2)


def _cross(draw: ImageDraw.ImageDraw, y: float, x: float, r: int = 6) -> None:
    """The place mark, edged in black like the pick mark."""
    for colour, w in ((TEXT_RGB, 6), (PLACE_RGB, 2)):
        draw.line((x - r, y - r, x + r, y + r), fill=colour, width=w)
        draw.line((x - r, y + r, x + r, y - r), fill=colour, width=w)


def _legend(draw: ImageDraw.ImageDraw, right: int, y: int, spatula: bool) -> None:
    """'o pick  x place' (or push from / push to) at the right end of the caption line."""
    font = _font(13)
    names = ("push from", "push to") if spatula else ("pick", "place")
    widths = [int(draw.textlength(n, font=font)) for n in names]
    x = right - sum(widths) - 56
    _circle(draw, y + 8, x + 8, 6)
    draw.text((x + 21, y), names[0], fill=TEXT_RGB, font=font)
    x += widths[0] + 35
    _cross(draw, y + 8, x + 8, 6)
    draw.text((x + 21, y), names[1], fill=TEXT_RGB, font=font)


def compose_frame(
    views: Mapping[str, np.ndarray],
    header: Image.Image,
    caption: str,
    marks: Marks | None = None,
    spatula: bool = False,
) -> Image.Image:
    """One GIF frame: the prompt strip, a caption (task, step, outcome) with the marks' legend, then the labelled
    front and top views side by side, the step's pick and place points marked on both."""
    top = header.height
    canvas = Image.new("RGB", (FRAME_W, top + 22 + LABEL_H + VIEW_H + MARGIN), "white")
    canvas.paste(header, (0, 0))
    draw = ImageDraw.Draw(canvas)
    draw.line((MARGIN, top, FRAME_W - MARGIN, top), fill=(200, 200, 200))
    draw.text((MARGIN, top + 4), caption, fill=CAPTION_RGB, font=_font(14, bold=True))
    if marks is not None:
        _legend(draw, FRAME_W - MARGIN, top + 4, spatula)
    y = top + 22
    for k, view in enumerate(VIEWS):
        x = MARGIN + k * (VIEW_W + MARGIN)
        draw.text((x, y), view, fill=TEXT_RGB, font=_font(14))
        image = Image.fromarray(np.ascontiguousarray(np.asarray(views[view]).transpose(1, 2, 0)))
        image = image.resize((VIEW_W, VIEW_H), Image.Resampling.BILINEAR)
        if marks is not None:  # drawn on the view itself, so a mark near an edge is clipped there
            (pick_r, pick_c), (place_r, place_c) = marks[view]
            on_view = ImageDraw.Draw(image)
            _circle(on_view, SCALE * pick_r, SCALE * pick_c, 9)
            _cross(on_view, SCALE * place_r, SCALE * place_c, 9)
        canvas.paste(image, (x, y + LABEL_H))
    return canvas


def episode_frames(
    observations: Sequence[Mapping[str, np.ndarray]],
    marks: Sequence[Marks],
    motion: Sequence[Sequence[Mapping[str, np.ndarray]]],
    prompt: str,
    assets: Mapping[str, dict],
    title: str,
    outcome: str,
    spatula: bool = False,
    hold_ms: int = OBSERVATION_MS,
) -> tuple[list[Image.Image], list[int]]:
    """Frames and their durations (ms) for T actions: for each step the observation the policy acted on, then the
    frames rendered during its action, all with that step's marks; last the final observation with the outcome.

    observations: T+1 view -> (3, H, W) RGB; marks: T; motion: T lists of view -> RGB (empty lists: no motion);
    hold_ms: how long each observation shows (the last one at least LAST_MS, a pause before the GIF loops)."""
    header = prompt_strip(prompt, assets)
    n = len(marks)
    frames: list[Image.Image] = []
    durations: list[int] = []
    for t in range(n):
        frames.append(compose_frame(observations[t], header, f"{title}   step {t + 1}/{n}", marks[t], spatula))
        durations.append(hold_ms)
        for views in motion[t]:
            frames.append(compose_frame(views, header, f"{title}   step {t + 1}/{n}: moving", marks[t], spatula))
            durations.append(MOTION_MS)
    frames.append(
        compose_frame(
            observations[n], header, f"{title}   after step {n}/{n}: {outcome}", marks[-1] if marks else None, spatula
        )
    )
    durations.append(max(hold_ms, LAST_MS))
    return frames, durations


def write_gif(frames: Sequence[Image.Image], durations: Sequence[int], path: str | Path) -> Path:
    """One palette for every frame, taken from the first and last, without dithering: colours stay put from frame
    to frame (no flicker), so the GIF stores little more than the moving pixels; measured on a two-step rollout,
    half the bytes and a twentieth of the time of a palette per frame."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    first, last = frames[0], frames[-1]
    both = Image.new("RGB", (first.width, first.height + last.height))
    both.paste(first, (0, 0))
    both.paste(last, (0, first.height))
    palette = both.quantize(colors=255, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    indexed = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    indexed[0].save(path, save_all=True, append_images=indexed[1:], duration=list(durations), loop=0)
    return path


@dataclass
class _Clock:
    """Wall and CPU seconds spent recording, so the runner can keep them out of an episode's timing."""

    wall: float = 0.0
    cpu: float = 0.0

    def add(self, since: tuple[float, float]) -> None:
        self.wall += time.perf_counter() - since[0]
        self.cpu += time.process_time() - since[1]


def _now() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


class Recorder:
    """Steps an env and keeps what its GIF needs: every observation, each action's marks, and (when the env has a
    midas `World`) frames rendered every MOTION_EVERY sim steps while the action runs. Rendering only reads the
    world, so a recorded episode is the same episode as an unrecorded one."""

    def __init__(self, env: Any) -> None:
        self.env = env
        self.world = getattr(getattr(env, "unwrapped", env), "world", None)  # None (e.g. VIMA-Bench): no motion
        self.spatula = False
        self.observations: list[dict[str, np.ndarray]] = []
        self.marks: list[Marks] = []
        self.motion: list[list[dict[str, np.ndarray]]] = []
        self.clock = _Clock()

    def start(self, obs: dict) -> None:
        """Begin a new episode at the observation `env.reset` returned."""
        self.spatula = int(obs.get("ee", 0)) == SPATULA
        self.observations, self.marks, self.motion = [obs["rgb"]], [], []
        self.clock = _Clock()

    def step(self, action: dict) -> tuple[dict, float, bool, bool, dict]:
        """`env.step(action)`, recording it; an action the env refuses raises as it would unrecorded."""
        since = _now()
        world, frames = self.world, []
        z0 = z1 = 0.0
        if world is not None:
            z0 = world.ray_down(*map(float, action["pose0_position"]))[1]
            z1 = world.ray_down(*map(float, action["pose1_position"]))[1]

            def grab() -> None:
                if world.sim_steps % MOTION_EVERY == 0:
                    t = _now()
                    frames.append({v: world.render(v)[0] for v in VIEWS})
                    self.clock.add(t)

            world.frame_hook = grab
        self.clock.add(since)
        try:
            out = self.env.step(action)
        finally:
            if world is not None:
                world.frame_hook = None
        since = _now()
        self.marks.append(action_marks(action["pose0_position"], action["pose1_position"], max(z0, 0.0), max(z1, 0.0)))
        self.motion.append(frames)
        self.observations.append(out[0]["rgb"])
        self.clock.add(since)
        return out

    def take_overhead(self) -> tuple[float, float]:
        """(wall, CPU) seconds spent recording since the last call."""
        spent = (self.clock.wall, self.clock.cpu)
        self.clock = _Clock()
        return spent

    def write(self, path: str | Path, prompt: str, assets: Mapping[str, dict], title: str, outcome: str) -> Path:
        frames, durations = episode_frames(
            self.observations, self.marks, self.motion, prompt, assets, title, outcome, self.spatula
        )
        return write_gif(frames, durations, path)
