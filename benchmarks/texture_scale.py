"""How large a texture's pattern looks on an object, in both simulators: twin scenes, close-up renders.

    python benchmarks/texture_scale.py [--tasks T1,T15] [--scenes 20] [--level L1] [--save DIR] [--json FILE]

For each scene (seed `EVAL_SEED_BASE + i`) the original is reset and its scene built in midas (as
benchmarks/twins.py does). Every object with a patterned texture (stripes, polka dots, swirls, paisleys and the
image textures; flat colours have no pattern to measure) is rendered straight from above by the same close-up camera
in both pybullet clients, after reset: 0.16 m square, 256 px, so 0.625 mm per pixel. Inside the object's mask, eroded by 2 px so
its outline does not count, the grey image is cut at its median, and the pattern's period is 2 / (the rate at
which neighbouring pixels change side, along rows and columns): stripes 1 cm apart give 10 mm.

The exact measurement is the texture window: a probe texture whose pixel encodes its own column and row is put on
every object in both simulators and rendered unlit from the same close-up; each pixel of the object, placed in the
body frame over the drawn box (x, y in -0.5..0.5), says which image column and row it shows, and a trimmed least
squares fit gives column = a + b x + c y and row likewise. Printed: per shape, both sides' median windows and their
largest coefficient gap (`midas.bench.assets.shapes.TEXTURE_WINDOW` holds the original's); then per texture kind, over loose
objects (a base's mask holds walls and rims, whose own windows cross the pattern), the median period on each side
and the median per-object ratio midas / original, a coarser check of what the window and the image give together;
below 1, midas draws the pattern finer. `--save` writes each pair of close-ups side by side as PNGs (midas
left), to look at. Needs `vima_bench` (docs/evaluation.md); without it, one line and
exit 0."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_json, add_level, add_tasks, twin_scenes, twin_tasks

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from midas.contract import EVAL_SEED_BASE, TASK_NUMBERS

SPAN = 0.16  # m: the close-up's side
PIXELS = 256
MM_PER_PX = 1000 * SPAN / PIXELS
EYE_HEIGHT = 0.5  # m above the table; the field of view is set so the table plane spans SPAN
ERODE = 2  # px taken off the mask's edge, so the object's outline is not counted as pattern
MIN_PIXELS = 200  # a mask smaller than this (mostly hidden) is skipped
FITTED = 0.6  # a window is a plane map when this share of the object's pixels lies within 0.02 of the fit


NEAR, FAR = 0.01, 2.0  # m: the close-up's clipping planes (the depth buffer is read against them)


def _render_from_above(client: int, centre: np.ndarray, **light: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgba, depth, segmentation) of the SPAN square around `centre` straight from above, in `client`; `light`
    goes to pybullet's renderer (the probe's render is unlit)."""
    import pybullet as p

    x, y = float(centre[0]), float(centre[1])
    view = p.computeViewMatrix([x, y, EYE_HEIGHT], [x, y, 0.0], [1.0, 0.0, 0.0], physicsClientId=client)
    fov = float(np.degrees(2 * np.arctan(SPAN / 2 / EYE_HEIGHT)))
    proj = p.computeProjectionMatrixFOV(fov, 1.0, NEAR, FAR, physicsClientId=client)
    _, _, rgba, depth, seg = p.getCameraImage(PIXELS, PIXELS, view, proj, renderer=p.ER_TINY_RENDERER,
                                              physicsClientId=client, **light)  # fmt: skip
    shape = (PIXELS, PIXELS)
    return (
        np.asarray(rgba).reshape(*shape, 4),
        np.asarray(depth, np.float64).reshape(shape),
        np.asarray(seg).reshape(shape),
    )


def close_up(client: int, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rgb, segmentation) of the square around `centre` seen straight from above, in `client`."""
    rgba, _, seg = _render_from_above(client, centre)
    return rgba[..., :3].astype(np.uint8), seg


def erode(mask: np.ndarray, px: int) -> np.ndarray:
    out = mask.copy()
    for _ in range(px):
        inner = out.copy()
        inner[1:] &= out[:-1]
        inner[:-1] &= out[1:]
        inner[:, 1:] &= out[:, :-1]
        inner[:, :-1] &= out[:, 1:]
        out = inner
    return out


def period_mm(rgb: np.ndarray, seg: np.ndarray, body: int) -> float | None:
    """The pattern's period inside `body`'s eroded mask (mm), from how often the grey image crosses its median;
    None for a mask too small to measure or a side without any crossing."""
    mask = erode(seg == body, ERODE)
    if mask.sum() < MIN_PIXELS:
        return None
    grey = rgb.astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    for axis in (0, 1):  # a 5 x 5 box blur first, so JPEG speckle on a dot's edge is not counted as pattern
        grey = sum(np.roll(grey, k, axis) for k in range(-2, 3)) / 5
    high = grey > np.median(grey[mask])
    changes = pairs = 0
    for axis in (0, 1):
        a = np.swapaxes(high, 0, axis)
        m = np.swapaxes(mask, 0, axis)
        both = m[1:] & m[:-1]
        changes += int((a[1:] != a[:-1])[both].sum())
        pairs += int(both.sum())
    if changes == 0:
        return None
    return 2 * pairs / changes * MM_PER_PX


def probe_texture(client: int) -> int:
    """A texture whose pixel says where in the image it is (red = column, green = row, out of 255), loaded in
    `client`: put on an object in both simulators, an unlit render shows which part of a texture each point of
    the object shows, whatever each simulator's UV conventions."""
    import tempfile

    import pybullet as p
    from PIL import Image

    col, row = np.meshgrid(np.arange(256), np.arange(256))
    img = np.stack([col, row, np.zeros_like(col)], -1).astype(np.uint8)
    path = Path(tempfile.gettempdir()) / "midas-uv-probe.png"
    Image.fromarray(img).save(path)
    return p.loadTexture(str(path), physicsClientId=client)


def uv_map(client: int, body: int, centre: np.ndarray, yaw: float, drawn: np.ndarray, texture: int) -> dict | None:
    """Which part of a texture image `body` shows from above, as an affine map from the body frame to the image:
    the probe put on every link, an unlit close-up, each pixel of the eroded mask placed in the body frame (the
    depth buffer gives its height, so a raised top is not taken for a larger one) and divided by the drawn box, so
    x and y run over -0.5..0.5; then image column and row (fractions of the image) fitted as a + b x + c y, by least
    squares trimmed to the pixels within 0.02 of the fit, which keeps a container's floor and drops its walls.
    None for a mask too small to measure."""
    import pybullet as p

    for link in range(-1, p.getNumJoints(body, physicsClientId=client)):
        p.changeVisualShape(body, link, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1], physicsClientId=client)
    rgba, depth, seg = _render_from_above(client, centre, shadow=0, lightAmbientCoeff=1.0, lightDiffuseCoeff=0.0,
                                          lightSpecularCoeff=0.0)  # fmt: skip
    img = rgba.astype(np.float64)
    mask = erode(seg == body, ERODE)
    if mask.sum() < MIN_PIXELS:
        return None
    rows, cols = np.nonzero(mask)
    scale = FAR * NEAR / (FAR - (FAR - NEAR) * depth[mask]) / EYE_HEIGHT  # distance from the eye over the table's
    # the view's up is +x: image rows run along world -x, columns along world -y
    wx = -(rows + 0.5 - PIXELS / 2) * SPAN / PIXELS * scale
    wy = -(cols + 0.5 - PIXELS / 2) * SPAN / PIXELS * scale
    c, s = np.cos(yaw), np.sin(yaw)
    bx, by = (c * wx + s * wy) / drawn[0], (-s * wx + c * wy) / drawn[1]
    design = np.column_stack([np.ones(len(bx)), bx, by])
    out = {}
    for name, channel in (("column", 0), ("row", 1)):
        raw = (img[..., channel][mask] + 0.5) / 256
        fits = []
        for shift in (0.0, 0.5):  # textures repeat: a window across the image's edge is fitted half a turn on
            t = (raw + shift) % 1.0
            keep = np.ones(len(t), bool)
            for _ in range(4):
                coef, *_ = np.linalg.lstsq(design[keep], t[keep], rcond=None)
                keep = np.abs(design @ coef - t) < 0.02
            coef[0] = (coef[0] - shift) % 1.0
            fits.append((float(keep.mean()), coef.tolist()))
        kept, coef = max(fits)
        out[name] = {"coef": coef, "kept": kept}
    return out


def measure_task(task: str, level: str, scenes: int, found: list[dict], save: Path | None) -> None:
    import pybullet as p

    from midas.bench.assets.shapes import SHAPES
    from midas.bench.assets.textures import get_texture
    from midas.evaluate.vima_scene import link_origin

    for twin in twin_scenes(task, level, scenes):
        i, raw, midas, spec = twin.index, twin.vima.original, twin.midas, twin.spec
        probes = probe_texture(raw.client_id), probe_texture(midas.world.client)
        for k, (vb, mb) in enumerate(zip(raw.meta_info["obj_id_to_info"], midas.world.objects)):
            o = spec.objects[k]
            kind = get_texture(o.texture).kind
            centre = np.asarray(link_origin(p, raw.client_id, vb))
            m_pos, m_yaw = midas.world.pose(mb)
            v_rgb, v_seg = close_up(raw.client_id, centre)
            m_rgb, m_seg = close_up(midas.world.client, centre)
            row = {"task": task, "seed": twin.seed, "shape": o.shape, "fixed": o.fixed,
                   "texture": o.texture, "kind": kind}  # fmt: skip
            if kind != "color":
                row["period"] = {"midas": period_mm(m_rgb, m_seg, mb), "original": period_mm(v_rgb, v_seg, vb)}
            drawn = SHAPES[o.shape].drawn_size(o.size)
            row["window"] = {"original": uv_map(raw.client_id, vb, centre, o.yaw, drawn, probes[0]),
                             "midas": uv_map(midas.world.client, mb, m_pos[:2], m_yaw, drawn, probes[1])}  # fmt: skip
            found.append(row)
            if save is not None and kind != "color":
                from PIL import Image

                save.mkdir(parents=True, exist_ok=True)
                name = f"T{TASK_NUMBERS[task]}-{i}-{k}-{o.shape}-{o.texture}".replace(" ", "_")
                Image.fromarray(np.concatenate([m_rgb, v_rgb], axis=1)).save(save / f"{name}.png")
        print(f"  T{TASK_NUMBERS[task]} scene {i}: measured", file=sys.stderr, flush=True)


def _window_text(w: dict) -> str:
    return " / ".join("(" + ", ".join(f"{x:+.2f}" for x in w[axis]["coef"]) + ")" for axis in ("column", "row"))


def print_windows(found: list[dict]) -> None:
    """Per shape: each side's median texture window and the largest gap between their coefficients."""
    print("| shape | objects | original: column / row = (a, b, c) | midas | largest gap | fitted % (original) |")
    print("|---|---|---|---|---|---|")
    for shape in sorted({r["shape"] for r in found}):
        rows = [r["window"] for r in found if r["shape"] == shape and all(r["window"].values())]
        fitted = [r for r in rows if min(r["original"][a]["kept"] for a in ("column", "row")) > FITTED]
        if not fitted:
            kept = (
                statistics.median(min(r["original"][a]["kept"] for a in ("column", "row")) for r in rows) if rows else 0
            )
            print(f"| {shape} | {len(rows)} | not a plane map ({100 * kept:.0f}% fitted) | | | |")
            continue
        med = {side: {axis: {"coef": np.median([r[side][axis]["coef"] for r in fitted], axis=0).tolist()}
                      for axis in ("column", "row")} for side in ("original", "midas")}  # fmt: skip
        gap = max(abs(a - b) for axis in ("column", "row")
                  for a, b in zip(med["original"][axis]["coef"], med["midas"][axis]["coef"]))  # fmt: skip
        kept = statistics.median(min(r["original"][a]["kept"] for a in ("column", "row")) for r in fitted)
        print(f"| {shape} | {len(fitted)} | {_window_text(med['original'])} | {_window_text(med['midas'])} | "
              f"{gap:.3f} | {100 * kept:.0f} |")  # fmt: skip


def print_periods(found: list[dict]) -> None:
    print("| texture kind | loose objects | period mm, midas | period mm, original | midas / original (median) |")
    print("|---|---|---|---|---|")
    # loose objects only: a base's mask holds its walls and rims, whose own windows cross the pattern
    measured = [r for r in found if not r["fixed"] and r.get("period") and all(r["period"].values())]
    for kind in sorted({r["kind"] for r in measured}):
        rows = [r["period"] for r in measured if r["kind"] == kind]
        m = statistics.median(r["midas"] for r in rows)
        v = statistics.median(r["original"] for r in rows)
        ratio = statistics.median(r["midas"] / r["original"] for r in rows)
        print(f"| {kind} | {len(rows)} | {m:.1f} | {v:.1f} | {ratio:.2f} |")
    if measured:
        print(f"\nAll {len(measured)} patterned loose objects: midas / original period, median "
              f"{statistics.median(r['period']['midas'] / r['period']['original'] for r in measured):.2f}")  # fmt: skip


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_tasks(ap, "T1,T15")
    ap.add_argument("--scenes", type=int, default=20, help="twin scenes (seeds) per task")
    add_level(ap)
    ap.add_argument("--save", type=Path, default=None, help="write each object's two close-ups here (midas left)")
    add_json(ap, "also write every object's measurements here")
    return ap


def main() -> int:
    args = parser().parse_args()
    tasks = twin_tasks("texture_scale", args.tasks)
    if isinstance(tasks, int):
        return tasks
    from benchmarks.fidelity import chatter_to_stderr

    found: list[dict] = []
    started = time.perf_counter()
    with chatter_to_stderr():
        for task in tasks:
            measure_task(task, args.level, args.scenes, found, args.save)
    print(f"{len(found)} objects, {args.scenes} twin scenes per task at {args.level} (seeds {EVAL_SEED_BASE} + i), "
          f"after reset, {(time.perf_counter() - started) / 60:.1f} min. Close-ups {SPAN} m / {PIXELS} px from above, "
          "the same camera in both simulators.\n")  # fmt: skip
    print("Texture windows: image column and row (fractions) = a + b x + c y over the body frame's drawn box\n")
    print_windows(found)
    print("\nPattern period inside the object (patterned textures only)\n")
    print_periods(found)
    if args.json:
        Path(args.json).write_text(json.dumps(found, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
