"""The shape encyclopedia: every object of VIMA-Bench (spec/vima-bench.md §4) with its size, symmetry and profile.

Names, roles, sizes, symmetries and profiles are restated from the §4 table, in its order, because prompts,
partitions and success checks refer to shapes by these exact names and numbers.

Deliberate differences from the §4 table (our meshes are built procedurally, so every object needs a real
volume, and a few §4 numbers describe a template rather than the object you see):

Heights of the flat bases are the original's, measured on VIMABench 97e0af1 by casting rays down on its bodies
(issue 21; its body origins are not at the geometry's centre, so their z says nothing about height):
- bowl: §4 gives z = 0; the original's bowl rim is 0.057 m high and its floor 0.011 m: a dish with a floor and
  a flared wall, so objects can sit "in" it.
- frame: §4 gives z = 0; the original's is 0.0025 m high: a flat square outline, drawn 0.18 m across with
  0.009 m bars (its mesh), that objects can lie inside.
- square: §4 gives (0.2, 0.04, 0.001). The original builds it from four 0.2 x 0.04 m bars centred on a 0.2 m
  outline, so it is drawn 0.24 m across with a 0.16 m hole; we sample poses with the (0.2, 0.2) footprint (with
  (0.2, 0.04) the sampler would let objects land on the outline); the original's is 0.0015 m high.
- three-sided rectangle: §4 gives z = 0; we draw 0.0005 m, below the line, so that where they cross the line is
  seen on top as in the original. Its walls are 0.04 m wide, centred on the nominal outline with the open side
  flush with it, as the original's are (`midas.bench.tasks.sweep`).
- line: §4's 0.001 m.
- The rectangle has no collision, like the original's (`ShapeSpec.solid`): blocks cross its side wall into the
  zone in T13, and its wide walls would otherwise catch blocks pushed along them. The line keeps its collision,
  a 1 mm curb (see `midas.bench.tasks.sweep` for why); the original's has none.

Drawn sizes (issue 19): §4's size is the box the original samples poses with, not always the object you see.
The original draws its kitting shapes (letters, cross, ring, ...) from meshes at a fixed mesh scale, and its
bowl, frame and pan from meshes of their own, so on screen they are smaller (letters about 0.10 m tall, the
1.6-scale kit shapes 0.096 m) or larger (the bowl 0.20 m) than §4 says. ``visible`` holds that drawn box, measured
on VIMABench 97e0af1 (mesh extents times its mesh scales, with its z shrink of 1.1): poses are still sampled with
``size``, and ``drawn_size`` gives the box the mesh is built to. A letter keeps the font's aspect that way, as the
original's do (its E is 0.058 m wide, its T 0.108).

Sampled sizes use one scale factor for all three axes. §4's random ranges (hexagon, pentagon, star: 0.128-0.144
with z 0.032-0.036; container: 0.15-0.17 square) all have the same low/high ratio on every axis. One factor
keeps a regular polygon regular and a container square, which is what the symmetry and profile values assume.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

TWO_PI = 2.0 * math.pi
Size = tuple[float, float, float]  # (x, y, z) in metres


@dataclass(frozen=True)
class ShapeSpec:
    """One object kind: what the task generators, the prompt text and the success checks need to know.

    ``symmetry`` is the smallest yaw that maps the shape onto itself, as §4 gives it: 2π means none, and 0 or None
    mean rotation is never checked for this shape (ring 0, round None, exactly as the table says).
    """

    name: str
    kind: str  # "dragged" | "base" | "sweep"
    size_low: Size
    size_high: Size
    symmetry: float | None
    profile: str | None  # "square" | "circle" | None (T15)
    hollow: bool = False
    alias: tuple[str, ...] = ()
    novel_name: tuple[str, ...] = ()
    # False for the sweep rectangle: like the original's (its rays hit nothing on it), it is drawn and segmented
    # but has no collision, so a pushed block slides over it.
    solid: bool = True
    # The box the object is drawn (and collided) at when its nominal size is the middle of [size_low, size_high];
    # None when that is the nominal size itself. See the module docstring.
    visible: Size | None = None
    # True for the original's kitting shapes and its pallet: pybullet collides a one-object OBJ mesh as its convex
    # hull, so the original's ring is a solid disc to suction and to a stacked object, a letter's counter can be
    # picked, and a pallet is a solid block.
    hull: bool = False
    # True for the original's kitting meshes: their origin is their bottom face, and the original puts every object's
    # origin at half its nominal height and renders its first observation before any physics step, so there these
    # stand half their nominal height above the table until the first action drops them (`spawn_lift`).
    origin_at_bottom: bool = False

    def drawn_size(self, size: np.ndarray) -> np.ndarray:
        """The mesh's box for an object of nominal `size`: scaled by `visible` over the nominal middle, so a task's
        own scaling (T6's heights, a 7x prompt image) carries over to what is drawn."""
        size = np.asarray(size, dtype=np.float64)
        if self.visible is None:
            return size
        middle = (np.asarray(self.size_low) + np.asarray(self.size_high)) / 2
        return size * np.asarray(self.visible) / middle

    def placed_centre(self, size: np.ndarray, origin_z: float) -> float:
        """The drawn mesh's centre height when the original puts this object's origin at `origin_z` and does not
        simulate (a first observation, a prompt's scene picture): the kitting meshes' origin is their bottom face,
        the others' their centre."""
        return float(origin_z + (self.drawn_size(size)[2] / 2 if self.origin_at_bottom else 0.0))

    def placed_bottom(self, size: np.ndarray, origin_z: float) -> float:
        """The drawn mesh's bottom height for the same placement (`placed_centre`)."""
        return self.placed_centre(size, origin_z) - float(self.drawn_size(size)[2]) / 2

    def spawn_lift(self, size: np.ndarray) -> float:
        """How far above its resting place the original shows an object where it spawned it (at reset, in T11's
        frames): half the nominal height for the kitting meshes, 0 for the others, whose origin is their centre.
        Measured on VIMABench 97e0af1: after reset, 480 physics steps drop every kitting shape by its origin's
        height, size z / 2, and the blocks, bowls and containers by at most 1 mm; in VIMA-Data's first frames the
        unmoved letters and kit shapes stand 2.5-3 px higher in the front view than in the second."""
        return self.placed_bottom(size, float(size[2]) / 2) if self.origin_at_bottom else 0.0

    def sample_size(self, rng: np.random.Generator) -> np.ndarray:
        """Draw a size in [size_low, size_high] with one scale factor for all axes (see the module docstring)."""
        low = np.asarray(self.size_low, dtype=np.float64)
        high = np.asarray(self.size_high, dtype=np.float64)
        return low + rng.uniform() * (high - low)


def _spec(name: str, kind: str, low: Size, high: Size | None = None, *, symmetry: float | None = None,
          profile: str | None = None, hollow: bool = False, alias: tuple[str, ...] = (),
          novel_name: tuple[str, ...] = (), solid: bool = True, visible: Size | None = None,
          hull: bool = False, origin_at_bottom: bool = False) -> ShapeSpec:  # fmt: skip
    """Table-row helper: ``high`` defaults to ``low`` for the many fixed-size shapes."""
    return ShapeSpec(name, kind, low, high or low, symmetry, profile, hollow, alias, novel_name, solid, visible, hull,
                     origin_at_bottom)  # fmt: skip


def _kit(name: str, low: Size, high: Size | None = None, **kw: Any) -> ShapeSpec:
    """A dragged shape the original loads from its kitting meshes: drawn at `visible`, collided as its hull."""
    return _spec(name, "dragged", low, high, hull=True, origin_at_bottom=True, **kw)


_LETTER: Size = (0.144, 0.144, 0.036)
_KIT: Size = (0.128, 0.128, 0.032)
_KIT_HIGH: Size = (0.144, 0.144, 0.036)  # upper end of the randomly sized kit shapes
# Drawn boxes of the original's kitting meshes (module docstring): the 1.8-scale meshes are 0.0327 m high, the
# 1.6-scale ones (cross, diamond, triangle, L, ring, round) 0.096 m across and 0.0291 m high.
_KIT16: Size = (0.096, 0.096, 0.0291)
_Z18 = 0.0327

_TABLE: tuple[ShapeSpec, ...] = (
    _kit("letter A", _LETTER, symmetry=TWO_PI, visible=(0.0898, 0.1025, _Z18)),
    _kit("letter E", _LETTER, symmetry=TWO_PI, visible=(0.0575, 0.1021, _Z18)),
    _kit("letter G", _LETTER, symmetry=TWO_PI, visible=(0.0817, 0.1048, _Z18)),
    _kit("letter T", _LETTER, symmetry=TWO_PI, visible=(0.108, 0.108, _Z18)),
    _kit("letter V", _LETTER, symmetry=TWO_PI, visible=(0.0845, 0.1021, _Z18)),
    _kit("letter M", (0.136, 0.136, 0.034), symmetry=TWO_PI, visible=(0.0918, 0.0965, 0.0309)),
    _kit("letter R", _LETTER, symmetry=TWO_PI, visible=(0.0729, 0.1021, _Z18)),
    _spec("block", "dragged", (0.07, 0.07, 0.07), symmetry=math.pi / 4, profile="square", alias=("cube",)),
    _spec("shorter block", "dragged", (0.07, 0.07, 0.03), symmetry=math.pi / 4, profile="square"),
    _kit("cross", _KIT, symmetry=math.pi, visible=_KIT16),
    _kit("diamond", _KIT, symmetry=math.pi, visible=(0.12, 0.096, 0.0291)),
    _kit("triangle", _KIT, symmetry=TWO_PI / 3, visible=_KIT16),
    _kit("flower", _LETTER, symmetry=math.pi / 2, visible=(0.108, 0.108, _Z18)),
    _kit("heart", _LETTER, symmetry=TWO_PI, visible=(0.1034, 0.095, _Z18)),
    _kit("hexagon", _KIT, _KIT_HIGH, symmetry=math.pi / 3, visible=(0.0935, 0.108, _Z18)),
    _kit("pentagon", _KIT, _KIT_HIGH, symmetry=TWO_PI / 5, visible=(0.1029, 0.0978, _Z18)),
    _kit("star", _KIT, _KIT_HIGH, symmetry=TWO_PI / 5, visible=(0.1036, 0.1089, _Z18)),
    _kit("L-shaped block", _KIT, symmetry=TWO_PI, alias=("L-shape",), visible=_KIT16),
    _kit("ring", _KIT, symmetry=0.0, profile="circle", visible=_KIT16),
    _kit("round", _KIT, symmetry=None, profile="circle", visible=_KIT16),
    _spec("bowl", "base", (0.17, 0.17, 0.057), symmetry=0.0, profile="circle", visible=(0.20, 0.20, 0.057)),
    _spec(
        "frame",
        "base",
        (0.225, 0.225, 0.0025),
        profile="square",
        hollow=True,
        novel_name=("zone",),
        visible=(0.18, 0.18, 0.0025),
    ),
    _spec("container", "base", (0.15, 0.15, 0.05), (0.17, 0.17, 0.05), profile="square"),
    _spec("square", "base", (0.2, 0.2, 0.0015), profile="square", hollow=True, visible=(0.24, 0.24, 0.0015)),
    # the original's pallet is one OBJ object, so it collides as its hull: a solid block whose top (0.0316 m, rays
    # down on twin scenes) is where anything put on it rests, whatever the gaps between its boards
    _spec("pallet", "base", (0.21, 0.175, 0.035), profile="square", visible=(0.21, 0.175, 0.0316), hull=True),
    # drawn long along body +x, its handle's way, as the original's mesh (the nominal size keeps §4's order)
    _spec("pan", "base", (0.16, 0.24, 0.03), symmetry=0.0, profile="circle", visible=(0.292, 0.169, 0.03)),
    _spec("small block", "sweep", (0.03, 0.03, 0.03)),
    _spec("three-sided rectangle", "sweep", (0.2, 0.2, 0.0005), solid=False),
    _spec("line", "sweep", (0.25, 0.04, 0.001)),
)

SHAPES: dict[str, ShapeSpec] = {spec.name: spec for spec in _TABLE}
_BY_ALIAS: dict[str, ShapeSpec] = {alias: spec for spec in _TABLE for alias in spec.alias}


def get_shape(name: str) -> ShapeSpec:
    """Look a shape up by its VIMA name or alias ("cube", "L-shape"); the error lists what would have worked."""
    spec = SHAPES.get(name) or _BY_ALIAS.get(name)
    if spec is None:
        valid = ", ".join(list(SHAPES) + list(_BY_ALIAS))
        raise KeyError(f"unknown shape {name!r}; valid names: {valid}")
    return spec


_LETTERS_TRAIN = ("letter A", "letter E", "letter G", "letter M", "letter T", "letter V")

# Named sets from §4, in the order §4 lists them.
TRAIN_DRAGGED: tuple[str, ...] = _LETTERS_TRAIN + (
    "block",
    "cross",
    "triangle",
    "flower",
    "heart",
    "ring",
    "pentagon",
    "L-shaped block",
)
TRAIN_ASYMMETRIC: tuple[str, ...] = _LETTERS_TRAIN + ("heart", "L-shaped block")
TRAIN_BASE: tuple[str, ...] = ("bowl", "frame", "container", "square")
L3_DRAGGED: tuple[str, ...] = ("letter R", "diamond", "hexagon", "round", "star")
L3_BASE: tuple[str, ...] = ("pallet", "pan")
DEFAULT_DRAGGED: tuple[str, ...] = TRAIN_DRAGGED + L3_DRAGGED
DEFAULT_BASE: tuple[str, ...] = ("pan", "bowl", "frame", "square", "container", "pallet")
# T3/T9 defaults: every dragged shape without rotational symmetry, derived from the table so it cannot drift.
ROTATION_SHAPES: tuple[str, ...] = tuple(
    spec.name for spec in _TABLE if spec.name in DEFAULT_DRAGGED and spec.symmetry == TWO_PI
)


# Which part of its texture image each shape shows, as the original's meshes map it (SCENE_VERSION 6): image
# column and row (fractions of the image, row 0 at the top) = a + b x + c y, for x and y the body frame over the
# drawn box (-0.5..0.5). Measured by `benchmarks/texture_scale.py` on twin scenes (a probe texture that encodes its
# own pixel, rendered unlit from above in both simulators; every object of a shape within 0.01). The original's
# kitting meshes show about a third of the image across the object, its box primitives (blocks, container) the
# quarter at the image's corner; midas showed the whole image on every shape, so its patterns were 3-4 times finer.
# The bowl, pan and pallet meshes of the original are unwrapped in pieces, not along a plane: their rows hold the
# median window centre and, on both axes, the geometric mean of the median local scales there; the square's bars
# are box primitives each, so it takes their window. A shape absent here (the sweep shapes) takes the box's.
BOX_WINDOW = ((0.875, 0.25, 0.0), (0.875, 0.0, 0.25))
TEXTURE_WINDOW: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "letter A": ((0.539, -0.317, 0.0), (0.457, 0.0, 0.362)),
    "letter E": ((0.296, -0.197, 0.0), (0.457, 0.0, 0.349)),
    "letter G": ((0.381, 0.255, 0.0), (0.837, 0.0, -0.327)),
    "letter T": ((0.167, 0.0, -0.333), (0.5, -0.333, 0.0)),
    "letter V": ((0.152, -0.304, 0.0), (0.428, 0.0, 0.367)),
    "letter M": ((0.451, -0.3, 0.0), (0.51, 0.0, 0.315)),
    "letter R": ((0.442, -0.233, 0.0), (0.837, 0.0, 0.327)),
    "block": BOX_WINDOW,
    "shorter block": BOX_WINDOW,
    "cross": ((0.166, 0.0, -0.333), (0.833, -0.333, 0.0)),
    "diamond": ((0.836, -0.328, -0.328), (0.384, -0.41, 0.262)),
    "triangle": ((0.562, -0.321, -0.16), (0.359, -0.16, 0.321)),
    "flower": ((0.189, 0.311, -0.311), (0.436, -0.312, -0.311)),
    "heart": ((0.455, 0.0, 0.223), (0.72, 0.558, 0.0)),
    "hexagon": ((0.716, -0.216, -0.433), (0.25, -0.375, 0.25)),
    "pentagon": ((0.49, -0.19, -0.249), (0.828, -0.262, 0.181)),
    "star": ((0.666, 0.329, -0.251), (0.773, -0.239, -0.346)),
    "L-shaped block": ((0.166, 0.0, 0.333), (0.5, 0.333, 0.0)),
    "ring": ((0.167, 0.081, -0.324), (0.501, -0.324, -0.081)),
    "round": ((0.208, 0.101, -0.402), (0.378, -0.402, -0.101)),
    "bowl": ((0.498, 0.55, 0.0), (0.827, 0.0, -0.55)),
    "frame": ((0.135, -0.27, 0.0), (0.865, 0.0, 0.27)),
    "container": ((0.875, 0.258, 0.0), (0.875, 0.0, 0.254)),
    "square": ((0.875, 0.25, 0.0), (0.878, 0.0, 0.25)),
    "pallet": ((0.42, 0.39, 0.0), (0.696, 0.0, -0.39)),
    "pan": ((0.235, 0.605, 0.0), (0.42, 0.0, -0.605)),
}
