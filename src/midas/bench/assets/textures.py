"""The texture encyclopedia: VIMA-Bench's 82 textures (spec/vima-bench.md §4), flat colours plus procedural look-alikes.

Names, order, the nine RGB values and the named sets are restated from §4: partitions and prompts refer to
textures by these names, and the default half-splits depend on the order. VIMA ships the patterned textures
as image files. We draw recognisable stand-ins instead, with vectorised numpy and fixed seeds, so every process
and every machine gets the same pixels. Where a pattern's layout changes what an object shows, it follows facts
measured on the original's images (SCENE_VERSION 6; `benchmarks/texture_scale.py`, docs/benchmark.md "Texture
scale"): 20 vertical stripes starting with the first colour; dots of the first colour on the second, 20% of the
area, on a staggered lattice 0.152 of the width by 0.0875 of the height; a 6 x 6 checkerboard of warm grey
(light at the corner); the rainbow as a gradient down the rows, magenta to red; swirls of 12 arms on white;
paisleys as light lace on the colour. The other image textures take the original's grain (how often a row and a
column cross the median) and mean colour: smaller bricks, finer tiles, upright wood grain, 20 tiger stripes. An
object shows only part of its image (each shape's window is shapes.TEXTURE_WINDOW), so these counts decide how many
stripes or dots a policy sees on it.

A dark texture takes every colour of its palette down by 0.3 in HSV value, clipped at 0. §4 states this for
flat colours, and applying the same rule to patterned ones keeps "darker" meaning one thing in T6.
"""

from __future__ import annotations

import colorsys
import functools
import io
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from PIL import Image

from midas.bench.assets.meshes import cache_dir, write_atomic

_VERSION = 3  # bump when any generated image changes, so cached PNGs are redrawn
_SIZE = 256

RGB = tuple[float, float, float]

# §4 flat colours, in §4's texture order.
_COLORS: dict[str, RGB] = {
    "blue": (0.306, 0.475, 0.655),
    "red": (1.0, 0.341, 0.349),
    "green": (0.349, 0.663, 0.310),
    "orange": (0.949, 0.557, 0.169),
    "yellow": (0.929, 0.788, 0.282),
    "purple": (0.690, 0.478, 0.631),
    "pink": (1.0, 0.616, 0.655),
    "cyan": (0.463, 0.718, 0.698),
    "olive": (0.502, 0.502, 0.0),
}
_PATTERN_COLORS = ("red", "yellow", "green", "blue", "purple")
_PAIRS = tuple((a, b) for i, a in enumerate(_PATTERN_COLORS) for b in _PATTERN_COLORS[i + 1 :])
_NO_DARK = ("olive",)

# Backgrounds of the one-colour patterns, and the representative colour of each image texture (used for text and
# as a fallback wherever a single colour is needed). The image generators below paint with the same values.
_SWIRL_BACKGROUND: RGB = (0.99, 0.99, 0.99)
_PAISLEY_LACE: RGB = (0.97, 0.95, 0.94)
_IMAGE_RGB: dict[str, RGB] = {
    "brick": (0.70, 0.43, 0.36),
    "tiles": (0.53, 0.52, 0.50),
    "wooden": (0.85, 0.68, 0.49),
    "granite": (0.70, 0.75, 0.73),
    "plastic": (0.84, 0.88, 0.92),
    "polka dot": (0.95, 0.95, 0.95),
    "checkerboard": (0.52, 0.51, 0.47),
    "tiger": (0.93, 0.53, 0.12),
    "magma": (0.26, 0.07, 0.02),
    "rainbow": (0.6, 0.6, 0.6),
}


def darken(rgb: RGB) -> RGB:
    """§4's dark variant: HSV value minus 0.3, clipped at 0."""
    h, s, v = colorsys.rgb_to_hsv(*rgb)
    r, g, b = colorsys.hsv_to_rgb(h, s, max(v - 0.3, 0.0))
    return (r, g, b)


@dataclass(frozen=True)
class TextureSpec:
    """One texture. ``rgb`` is the flat colour, or the dominant colour of a patterned texture."""

    name: str
    kind: str  # "color" | "stripe" | "polka dot" | "swirl" | "paisley" | "image"
    rgb: RGB
    colors: tuple[str, ...] = ()
    dark: bool = False

    def image(self) -> np.ndarray | None:
        """(256, 256, 3) uint8 procedural image (read-only, shared); None for a flat colour."""
        return None if self.kind == "color" else _render(self.name)


def _base_entries() -> list[TextureSpec]:
    entries = [TextureSpec(name, "image", rgb) for name, rgb in _IMAGE_RGB.items()]
    for kind in ("stripe", "polka dot"):
        entries += [TextureSpec(f"{a} and {b} {kind}", kind, _COLORS[a], (a, b)) for a, b in _PAIRS]
    for kind in ("swirl", "paisley"):
        entries += [TextureSpec(f"{c} {kind}", kind, _COLORS[c], (c,)) for c in _PATTERN_COLORS]
    entries += [TextureSpec(c, "color", rgb, (c,)) for c, rgb in _COLORS.items()]
    return entries


def _dark(spec: TextureSpec) -> TextureSpec:
    return TextureSpec(f"dark {spec.name}", spec.kind, darken(spec.rgb), spec.colors, dark=True)


def _has_dark(spec: TextureSpec) -> bool:
    return spec.kind not in ("image", "paisley") and spec.name not in _NO_DARK


_BASE = _base_entries()
BASE_ORDER: tuple[str, ...] = tuple(s.name for s in _BASE)
TEXTURES: dict[str, TextureSpec] = {s.name: s for s in _BASE + [_dark(s) for s in _BASE if _has_dark(s)]}


def get_texture(name: str) -> TextureSpec:
    """Look a texture up by its exact name; the error lists every valid one."""
    try:
        return TEXTURES[name]
    except KeyError:
        raise KeyError(f"unknown texture {name!r}; valid names: {', '.join(TEXTURES)}") from None


def _with_dark(names: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(n for name in names for n in (name, f"dark {name}"))


# Named sets of §4.
COLOR_SET_1: tuple[str, ...] = (
    "red", "green", "yellow", "granite", "polka dot", "tiger", "rainbow",
    "red and yellow stripe", "yellow and green stripe",
    "red and yellow polka dot", "red and green polka dot", "red and blue polka dot",
    "yellow and blue polka dot", "green and blue polka dot",
    "red swirl", "green swirl", "red paisley", "yellow paisley", "green paisley",
)  # fmt: skip
COLOR_SET_2: tuple[str, ...] = (
    "blue", "purple", "cyan", "olive", "tiles", "wooden", "plastic", "checkerboard",
    "red and blue stripe", "yellow and blue stripe", "red and purple stripe", "yellow and purple stripe",
    "green and purple stripe", "blue and purple stripe",
    "yellow and purple polka dot", "green and purple polka dot", "blue and purple polka dot",
    "purple swirl", "blue swirl", "blue paisley",
)  # fmt: skip
NEVER_IN_TRAIN: tuple[str, ...] = (
    "brick", "magma", "red and green stripe", "green and blue stripe", "red and purple polka dot",
    "yellow and green polka dot", "yellow swirl", "purple paisley", "orange", "pink",
)  # fmt: skip
# T6 train: red, green, yellow and set 1's stripes, polka dots and swirls (all red/yellow/green based), each
# followed by its dark version. The L2 set does the same for set 2's blue/purple-based entries and cyan.
T6_TRAIN: tuple[str, ...] = _with_dark(
    ("red", "green", "yellow") + tuple(n for n in COLOR_SET_1 if TEXTURES[n].kind in ("stripe", "polka dot", "swirl"))
)
T6_L2: tuple[str, ...] = _with_dark(
    ("blue", "purple", "cyan") + tuple(n for n in COLOR_SET_2 if TEXTURES[n].kind in ("stripe", "polka dot", "swirl"))
)
DEFAULT_DRAGGED: tuple[str, ...] = BASE_ORDER[:24]
DEFAULT_BASE: tuple[str, ...] = BASE_ORDER[24:]
# T6/T8 default dragged list: every base entry that has a dark version, each followed by it (33 pairs = 66).
T6_DEFAULT_DRAGGED: tuple[str, ...] = _with_dark(tuple(s.name for s in _BASE if _has_dark(s)))


def texture_file(name: str) -> str | None:
    """Image file of a patterned texture for pybullet's ``loadTexture``, drawn once per cache; None for a flat
    colour. Uncompressed BMP, not PNG: the same pixels, and pybullet loads it in 1.8 ms instead of 2.9 (measured),
    which counts because every reset of a world loads its textures again."""
    spec = get_texture(name)
    if spec.kind == "color":
        return None
    folder = cache_dir() / "textures"
    path = folder / f"{name.replace(' ', '_')}-v{_VERSION}.bmp"
    if not path.exists():
        folder.mkdir(parents=True, exist_ok=True)
        bmp = io.BytesIO()
        Image.fromarray(spec.image()).save(bmp, format="BMP")
        write_atomic(path, bmp.getvalue())
    return str(path)


# --------------------------------------------------------------------------------------------------------------
# Drawing. Patterns produce a label map that a palette colours, so a dark variant is the same map with a dark
# palette and both exact §4 colours appear in the pixels. Label maps are cached: each is shared by every colour
# of its pattern. Image textures paint continuous colour directly.

_Y, _X = np.mgrid[0:_SIZE, 0:_SIZE].astype(np.float64)


def _paint(labels: np.ndarray, palette: list[RGB]) -> np.ndarray:
    return np.round(np.asarray(palette) * 255).astype(np.uint8)[labels]


def _to_uint8(img: np.ndarray) -> np.ndarray:
    return np.round(np.clip(img, 0.0, 1.0) * 255).astype(np.uint8)


def _value_noise(rng: np.random.Generator, cells: int) -> np.ndarray:
    """Smooth noise in [0, 1]: random values on a cells x cells grid, interpolated with a smoothstep."""
    grid = rng.uniform(size=(cells + 1, cells + 1))
    gx, gy = _X * cells / _SIZE, _Y * cells / _SIZE
    ix, iy = gx.astype(int), gy.astype(int)
    fx, fy = gx - ix, gy - iy
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    top = grid[iy, ix] * (1 - fx) + grid[iy, ix + 1] * fx
    bottom = grid[iy + 1, ix] * (1 - fx) + grid[iy + 1, ix + 1] * fx
    return top * (1 - fy) + bottom * fy


def _fractal(rng: np.random.Generator, octaves: int, cells: int = 4) -> np.ndarray:
    """Octaves of value noise, each twice as fine and half as strong, normalised back to [0, 1]."""
    weights = 0.5 ** np.arange(octaves)
    layers = np.stack([_value_noise(rng, cells * 2**o) for o in range(octaves)])
    return np.tensordot(weights, layers, axes=1) / weights.sum()


def _mix(a: RGB, b: RGB, t: np.ndarray) -> np.ndarray:
    return np.asarray(a) * (1 - t[..., None]) + np.asarray(b) * t[..., None]


@functools.cache
def _stripe_labels() -> np.ndarray:
    """20 vertical stripes of equal width across the image, the first colour's first (the original's layout)."""
    return ((_X * 20 // _SIZE) % 2).astype(np.intp)


@functools.cache
def _dot_labels() -> np.ndarray:
    """1 on the dots: rows 0.0875 of the height apart from 0.05 down, dots 0.152 of the width apart from 0.119 in,
    every other row shifted half a step, each dot 0.054 of the width by 0.065 of the height across (the original's
    image is 1920 x 1600 and maps onto the same square of the object, so its round dots are ellipses there)."""
    u, v = (_X + 0.5) / _SIZE, (_Y + 0.5) / _SIZE
    row = np.round((v - 0.05) / 0.0875)
    dy = v - (0.05 + row * 0.0875)
    shift = 0.119 - 0.076 * (row % 2)
    dx = (u - shift + 0.076) % 0.152 - 0.076
    return ((dx / 0.027) ** 2 + (dy / 0.0325) ** 2 <= 1.0).astype(np.intp)


@functools.cache
def _swirl_labels() -> np.ndarray:
    dx, dy = _X - _SIZE / 2 + 0.5, _Y - _SIZE / 2 + 0.5
    r, theta = np.hypot(dx, dy), np.arctan2(dy, dx)
    return (np.sin(12 * theta + r / 4.0) > 0).astype(np.intp)  # 12 arms, turning ~150 deg from centre to edge


@functools.cache
def _paisley_labels() -> np.ndarray:
    """1 on the light lace: a staggered 7 x 7 of small curled teardrops, each with an eye, and tiny dots between
    them. The original's paisleys are light lace on the colour, 37% of the area, fine enough to change about 86
    times along a row of its 448 px image; this draws the same coverage and grain."""
    rng = np.random.default_rng(7)
    labels = np.zeros(_X.shape, dtype=np.intp)
    tail, half_angle = 2.6, math.asin(1 / 2.6)
    scale, step = 6.5, _SIZE / 7
    for row in range(8):
        for col in range(8):
            cx = (col + 0.5 * (row % 2)) * step
            cy = row * step
            phi = rng.uniform(0, 2 * math.pi)
            c, s = math.cos(phi), math.sin(phi)
            u = ((_X - cx) * c + (_Y - cy) * s) / scale
            v = (-(_X - cx) * s + (_Y - cy) * c) / scale
            bend = 1.1 * (np.hypot(u, v) / tail) ** 2  # curl grows toward the tip
            u, v = u * np.cos(bend) - v * np.sin(bend), u * np.sin(bend) + v * np.cos(bend)
            head = u * u + v * v <= 1.0
            cone = (u >= 0) & (u <= tail) & (np.abs(v) <= (tail - u) * math.tan(half_angle))
            eye = (u - 0.05) ** 2 + v * v <= 0.45**2
            labels[(head | cone) & ~eye] = 1
    dots = (((_X + 3) % 9 - 4) ** 2 + ((_Y + 3) % 9 - 4) ** 2 <= 2.5**2) & ~labels.astype(bool)
    labels[dots] = 1
    return labels


def _brick() -> np.ndarray:
    """Rows 15 px high of bricks 30 px long in light mortar: the original's image has about 17 rows and 8 bricks a
    row (the image textures below take its grain, counted as changes along a row and a column, and its mean)."""
    rng = np.random.default_rng(11)
    row = (_Y // 15).astype(int)
    shifted = _X + (row % 2) * 15
    col = (shifted // 30).astype(int)
    mortar = (_Y % 15 < 2) | (shifted % 30 < 2)
    shade = rng.uniform(0.88, 1.1, size=(row.max() + 1, col.max() + 1))[row, col]
    grain = 0.94 + 0.12 * _value_noise(rng, 64)
    img = np.asarray(_IMAGE_RGB["brick"]) * (shade * grain)[..., None]
    img[mortar] = (0.80, 0.78, 0.74)
    return _to_uint8(img)


def _tiles() -> np.ndarray:
    """16 px tiles in two greys and dark grout, four times the old count: the original's 23 changes a row."""
    rng = np.random.default_rng(12)
    grout = (_X % 16 < 2) | (_Y % 16 < 2)
    checker = ((_X // 16 + _Y // 16) % 2).astype(bool)
    base = np.where(checker, 0.60, 0.50) + 0.03 * (_value_noise(rng, 32) - 0.5)
    img = np.repeat(base[..., None], 3, axis=2) * np.array([1.0, 0.99, 0.96])
    img[grout] = (0.42, 0.42, 0.44)
    return _to_uint8(img)


def _wooden() -> np.ndarray:
    """Light grain running down the image, 11 bands across (the original's planks stand upright)."""
    rng = np.random.default_rng(13)
    warp = _fractal(rng, 3, cells=3)
    rings = 0.5 + 0.5 * np.sin(2 * math.pi * (_X / _SIZE * 11 + 1.6 * warp))
    streaks = _value_noise(rng, 64) * 0.25
    t = np.clip(rings**3 * 0.8 + streaks, 0, 1)
    return _to_uint8(_mix((0.92, 0.76, 0.57), (0.72, 0.52, 0.34), t))


def _granite() -> np.ndarray:
    """Light green-grey with blobs of dark mica, white quartz and pink feldspar: thresholded fine noise."""
    rng = np.random.default_rng(14)
    grey = 0.77 + 0.12 * (_fractal(rng, 3, cells=8) - 0.5) + 0.05 * (rng.uniform(size=_X.shape) - 0.5)
    img = grey[..., None] * np.array([0.97, 1.03, 1.0])
    for color, threshold in (((0.78, 0.66, 0.64), 0.74), ((0.95, 0.95, 0.94), 0.76), ((0.25, 0.27, 0.3), 0.72)):
        img[_value_noise(rng, 48) > threshold] = color
    return _to_uint8(img)


def _plastic() -> np.ndarray:
    rng = np.random.default_rng(15)
    gloss = np.exp(-(((_X - 80) / 90) ** 2 + ((_Y - 70) / 70) ** 2)) * 0.12
    noise = 0.015 * (_value_noise(rng, 32) - 0.5)
    return _to_uint8(np.asarray(_IMAGE_RGB["plastic"]) + (gloss + noise)[..., None])


def _polka_image() -> np.ndarray:
    return _paint(_dot_labels(), [(0.95, 0.95, 0.95), (0.05, 0.05, 0.05)])


def _checkerboard() -> np.ndarray:
    """6 x 6 squares, light at the corner: a veined warm light grey and a dark grey, the original's means."""
    rng = np.random.default_rng(18)
    dark = ((_X * 6 // _SIZE + _Y * 6 // _SIZE) % 2).astype(bool)
    veins = 0.06 * (_fractal(rng, 4, cells=6) - 0.5)
    img = np.where(dark[..., None], (0.304, 0.301, 0.284), (0.742, 0.721, 0.661)) + veins[..., None]
    return _to_uint8(img)


def _tiger() -> np.ndarray:
    rng = np.random.default_rng(16)
    warp = _fractal(rng, 3, cells=3)
    wave = np.sin(2 * math.pi * (_X / _SIZE * 20 + 0.9 * warp + 0.15 * np.sin(_Y / 40)))  # the original's 20
    width = 0.45 + 0.35 * _value_noise(rng, 6)  # stripes thicken and thin along their length
    stripe = wave > 1 - width
    img = _mix(_IMAGE_RGB["tiger"], (0.98, 0.72, 0.35), _value_noise(rng, 8) * 0.6)
    img[stripe] = (0.06, 0.05, 0.04)
    return _to_uint8(img)


def _magma() -> np.ndarray:
    rng = np.random.default_rng(17)
    turbulence = np.abs(2 * _fractal(rng, 4, cells=12) - 1)  # four times the old grain, as the original's
    heat = np.clip(1 - turbulence * 3.2, 0, 1) ** 1.5  # bright cracks where the noise crosses its midpoint
    stops = [0.0, 0.35, 0.7, 1.0]
    palette = np.array([(0.03, 0.01, 0.01), (0.2, 0.03, 0.01), (0.75, 0.22, 0.03), (1.0, 0.7, 0.2)])
    img = np.stack([np.interp(heat, stops, palette[:, ch]) for ch in range(3)], axis=-1)
    return _to_uint8(img)


# The original's rainbow down its rows, sampled every tenth of the height: one colour per row, magenta to red.
_RAINBOW_STOPS = ((0.0, (1.0, 0.0, 0.78)), (0.1, (1.0, 0.0, 0.78)), (0.2, (0.26, 0.0, 0.59)), (0.3, (0.0, 0.22, 0.67)),
                  (0.4, (0.0, 0.91, 0.99)), (0.5, (0.0, 0.76, 0.44)), (0.6, (0.25, 0.79, 0.11)),
                  (0.7, (0.91, 0.99, 0.02)), (0.8, (1.0, 0.53, 0.0)), (0.9, (1.0, 0.0, 0.01)), (1.0, (1.0, 0.0, 0.01)))  # fmt: skip


def _rainbow() -> np.ndarray:
    at = np.array([t for t, _ in _RAINBOW_STOPS])
    rgb = np.array([c for _, c in _RAINBOW_STOPS])
    v = (_Y + 0.5) / _SIZE
    return _to_uint8(np.stack([np.interp(v, at, rgb[:, ch]) for ch in range(3)], axis=-1))


_IMAGES: dict[str, Callable[[], np.ndarray]] = {
    "brick": _brick,
    "tiles": _tiles,
    "wooden": _wooden,
    "granite": _granite,
    "plastic": _plastic,
    "polka dot": _polka_image,
    "checkerboard": _checkerboard,
    "tiger": _tiger,
    "magma": _magma,
    "rainbow": _rainbow,
}


@functools.cache
def _render(name: str) -> np.ndarray:
    spec = TEXTURES[name]
    if spec.kind == "image":
        image = _IMAGES[name]()
    else:
        colors = [_COLORS[c] for c in spec.colors]
        if spec.kind == "stripe":
            labels, palette = _stripe_labels(), colors
        elif spec.kind == "polka dot":
            labels, palette = _dot_labels(), colors[::-1]  # dots of the first colour on the second
        elif spec.kind == "swirl":
            labels, palette = _swirl_labels(), [_SWIRL_BACKGROUND, *colors]
        else:
            labels, palette = _paisley_labels(), [*colors, _PAISLEY_LACE]  # light lace on the colour
        image = _paint(labels, [darken(c) for c in palette] if spec.dark else palette)
    image.setflags(write=False)
    return image
