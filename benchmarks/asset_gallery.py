"""Contact sheet of the procedural asset library: every shape rendered by pybullet, and every texture swatch.

Shapes are rendered by pybullet's CPU TinyRenderer, the renderer the benchmark itself uses, with a texture from
texture_file. So the sheet checks the whole path a task takes: OBJ, UVs, PNG, loadTexture. It is not a plot of
the meshes.

    .venv/bin/python benchmarks/asset_gallery.py --out reports/assets.png
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pybullet as p

from midas.bench.assets import SHAPES, TEXTURES, build_geometry, get_texture, texture_file

# One texture per shape, cycling through kinds so the sheet also shows patterns on curved and thin geometry.
_SHOWCASE = (
    "red and yellow stripe", "blue", "wooden", "green swirl", "red and blue polka dot", "tiger", "purple paisley",
    "brick", "granite", "checkerboard", "magma", "rainbow", "yellow and purple stripe", "dark red",
    "plastic", "tiles", "polka dot", "cyan", "green and blue polka dot",
)  # fmt: skip


def render_shape(client: int, name: str, texture: str, pixels: int = 220) -> np.ndarray:
    """One object at the origin, seen from 55° above the -y side (letters read upright), as RGB uint8."""
    spec = SHAPES[name]
    geometry = build_geometry(name, spec.size_high)
    tex = get_texture(texture)
    col = p.createCollisionShape(p.GEOM_MESH, fileName=geometry.collision_path, physicsClientId=client)
    vis = p.createVisualShape(
        p.GEOM_MESH, fileName=geometry.visual_path, rgbaColor=(*tex.rgb, 1.0), physicsClientId=client
    )
    body = p.createMultiBody(0.0, col, vis, basePosition=(0, 0, geometry.half_extents[2]), physicsClientId=client)
    path = texture_file(texture)
    if path is not None:
        tid = p.loadTexture(path, physicsClientId=client)
        p.changeVisualShape(body, -1, textureUniqueId=tid, rgbaColor=(1, 1, 1, 1), physicsClientId=client)
    reach = float(np.linalg.norm(spec.size_high)) * 2.0
    elevation = math.radians(55)
    eye = (0.0, -reach * math.cos(elevation), reach * math.sin(elevation))
    view = p.computeViewMatrix(eye, (0, 0, geometry.half_extents[2]), (0, 0, 1))
    proj = p.computeProjectionMatrixFOV(30, 1.0, 0.01, 10.0)
    _, _, rgba, _, _ = p.getCameraImage(pixels, pixels, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=client)
    p.removeBody(body, physicsClientId=client)
    return np.reshape(rgba, (pixels, pixels, 4))[:, :, :3].astype(np.uint8)


def swatch(name: str) -> np.ndarray:
    image = get_texture(name).image()
    if image is None:
        image = np.full((256, 256, 3), np.round(np.array(get_texture(name).rgb) * 255), dtype=np.uint8)
    return image


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="reports/assets.png", help="PNG path of the contact sheet")
    return ap


def main() -> None:
    args = parser().parse_args()

    client = p.connect(p.DIRECT)
    start = time.perf_counter()
    shapes = [
        (name, _SHOWCASE[i % len(_SHOWCASE)], render_shape(client, name, _SHOWCASE[i % len(_SHOWCASE)]))
        for i, name in enumerate(SHAPES)
    ]
    p.disconnect(client)
    rendered = time.perf_counter() - start

    cols = 8
    shape_rows = math.ceil(len(shapes) / cols)
    tex_rows = math.ceil(len(TEXTURES) / cols)
    fig, axes = plt.subplots(shape_rows + tex_rows, cols, figsize=(cols * 2.2, (shape_rows + tex_rows) * 2.35))
    for ax in axes.flat:
        ax.axis("off")
    for ax, (name, texture, image) in zip(axes.flat, shapes):
        parts = len(build_geometry(name, SHAPES[name].size_high).collision_parts)
        ax.imshow(image)
        ax.set_title(f"{name}\n{texture} · {parts} parts", fontsize=7)
    for ax, name in zip(axes[shape_rows:].flat, TEXTURES):
        ax.imshow(swatch(name))
        ax.set_title(name, fontsize=7)
    fig.suptitle(
        f"midas procedural assets: {len(shapes)} shapes (rendered in {rendered:.1f} s), {len(TEXTURES)} textures"
    )
    fig.tight_layout(rect=(0, 0, 1, 0.985))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
