"""Procedural geometry for every shape in ``shapes.SHAPES``: a textured visual mesh plus convex collision pieces.

Nothing is downloaded. We build from facts instead: VIMA's shape names and sizes (§4), the letters'
outlines from the DejaVu Sans Bold font that matplotlib bundles, and simple parametric outlines for the rest.

Body frame: the origin is the centre of the axis-aligned bounding box (the pan's is its dish's centre, below), so an
object resting on the table has its origin at z = size_z / 2. The x and y extents equal size[0] and size[1], and the z extent equals size[2].
2-D outlines are stretched on each axis to fill the footprint, so a regular polygon in a square box is slightly
irregular (triangle and hexagon 15 %, pentagon 5 %). The symmetry values of §4 are therefore nominal, as they
are for VIMA's own meshes.

One idea over 500 lines: the geometry of every shape. Each builder is a few lines of outline; kept together so the
frame and the conventions below are stated once for all of them.

Orientation conventions that task code relies on:
- every shape lies in its body frame as the original's mesh does, so one yaw is one pose in both simulators
  (`benchmarks/shape_frames.py` measures it; docs/benchmark.md "Shape frames"). Letters read with glyph-right =
  body +x and glyph-up = body +y, except the T, whose glyph-up is body +x (its crossbar on +x), as the original's
  T mesh lies; the prompt images are rendered at yaw π/2, so A, E, G, M, R, V show upright there and T on its side,
  as in the original and in VIMA's released data. The triangle's and the pentagon's corner points to body -y,
  a star's point to body +x;
- the three-sided rectangle is open on its body **+y** side. Placed at yaw -90° as in T12 and T13, the
  opening then faces world +x, toward the block piles;
- the pan's origin is its dish's centre, not its box's, and its handle points to body +x, as the original's mesh
  lies (`benchmarks/shape_frames.py --bases`; SCENE_VERSION 6): placing an object at a pan's origin puts it in the
  dish;
- the bowl, pan and container have floors at the bottom of their box. The pallet's deck is its top 0.01 m.

The original's kitting shapes (letters, ring, cross, ...) and its pallet (``ShapeSpec.hull``) collide as one piece, the convex
hull of the whole mesh, because that is how pybullet loads the original's one-object OBJ files: a ring is a disc
to suction and to what is stacked on it. Every other shape's collision follows its visible outline.

Collision pieces are convex "lofts": a convex polygon at one height joined to another convex polygon at a second
height. Prisms are the special case where the two are the same. Concave outlines become prisms through a
Hertel-Mehlhorn partition of their ear-clipping triangulation. Dish walls (bowl, pan) become sloped wall
segments. pybullet takes each piece as the convex hull of its vertices. ``collision_path`` holds one OBJ object per
piece, and ``createCollisionShape(GEOM_MESH, fileName=collision_path)`` turns that into a compound of the
same hulls. The per-shape vertex lists cannot go straight in, because ``createCollisionShapeArray``
takes no vertex lists.

Files are cached on disk by (name, size rounded to 0.1 mm) and in memory. Several worker processes may build the
same asset at once, so every file is written to a temporary name and moved into place with ``os.replace``.
"""

from __future__ import annotations

import functools
import itertools
import math
import os
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import mapbox_earcut
import numpy as np
from matplotlib.font_manager import FontProperties
from matplotlib.path import Path as MplPath
from matplotlib.textpath import TextPath

from midas.bench.assets.shapes import BOX_WINDOW, TEXTURE_WINDOW, get_shape

# Bump whenever the generated geometry changes, so stale files in a shared cache are never reused.
_VERSION = 6

_FONT = FontProperties(family="DejaVu Sans", weight="bold")
_CURVE_SAMPLES = 6  # points per quadratic/cubic glyph segment before simplification
_LETTER_TOLERANCE = 4e-4  # metres; outline simplification keeps letters under ~30 convex pieces
_CIRCLE_SEGMENTS = 32  # visual resolution of round outlines
_DISH_COLLISION_SEGMENTS = 16  # wall pieces of the bowl and the pan (physics cost grows with the count)

# Bar widths and wall thicknesses, in metres (see the shapes module docstring for the heights).
_FRAME_BAR = 0.009  # the original's zone mesh
_SQUARE_BAR = 0.04
# The three-sided rectangle's walls: 0.04 m, as wide as the original's (10 px in its top view, at T12 and T13 alike).
RECTANGLE_BAR = 0.04
_CONTAINER_WALL = 0.008
_CONTAINER_FLOOR = 0.006
_PALLET_DECK = 0.01
_PALLET_STRINGER = 0.022
_PALLET_BOARDS = 5

Rings = list[np.ndarray]  # first ring = outer outline, the rest = holes; each (n, 2)
Part = tuple[np.ndarray, np.ndarray]  # (bottom ring (k, 3), top ring (k, 3)) of one convex loft
Built = tuple[np.ndarray, list[Part]]  # (visual triangles (m, 3, 3), convex parts)


@dataclass(frozen=True)
class Geometry:
    """Everything needed to put one shape into pybullet at one size.

    ``collision_parts[i]`` is (2k, 3): the k vertices of the piece's bottom polygon, then the k of its top polygon.
    """

    visual_path: str
    collision_parts: tuple[np.ndarray, ...]
    half_extents: tuple[float, float, float]
    collision_path: str


def cache_dir() -> Path:
    """Where generated assets live. $MIDAS_CACHE is read on every call, so tests and workers can redirect it."""
    root = os.environ.get("MIDAS_CACHE")
    path = (Path(root) if root else Path.home() / ".cache" / "midas") / "assets"
    if path not in _MADE:  # a mkdir per call was ~0.2 ms, and every spawned object asks; writers mkdir again
        path.mkdir(parents=True, exist_ok=True)
        _MADE.add(path)
    return path


_MADE: set[Path] = set()


def build_geometry(name: str, size: Sequence[float]) -> Geometry:
    """Geometry of shape ``name`` (name or alias) at ``size`` (x, y, z metres), built once and then reused."""
    spec = get_shape(name)
    arr = np.asarray(size, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"size must be three positive numbers, got {size!r}")
    key = tuple(int(v) for v in np.round(arr * 1e4))
    return _cached_geometry(spec.name, key, str(cache_dir()))


@functools.lru_cache(maxsize=1024)
def _cached_geometry(name: str, key: tuple[int, ...], root: str) -> Geometry:
    stem = f"{name.replace(' ', '_').replace('-', '_')}-{'x'.join(map(str, key))}-v{_VERSION}"
    visual = Path(root) / f"{stem}.obj"
    collision = Path(root) / f"{stem}.collision.obj"
    if not (visual.exists() and collision.exists()):
        Path(root).mkdir(parents=True, exist_ok=True)  # cache_dir made it once; it may have gone since
        size = np.array(key, dtype=np.float64) * 1e-4
        triangles, parts = _centred(*_BUILDERS[name](size), xy=name not in _OWN_ORIGIN)
        if get_shape(name).hull:
            parts = [_hull_prism(triangles)]
        flat = triangles.reshape(-1, 3)
        hx, hy, hz = (float(h) for h in (flat.max(axis=0) - flat.min(axis=0)) / 2)
        write_atomic(visual, _visual_obj(triangles, name).encode())
        write_atomic(collision, _collision_obj(parts, (hx, hy, hz)).encode())
    # Read back even right after writing, so a fresh build and a cache hit return bit-identical parts.
    collision_parts, half_extents = _read_collision_obj(collision)
    return Geometry(str(visual), collision_parts, half_extents, str(collision))


# --------------------------------------------------------------------------------------------------------------
# 2-D polygon tools


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _oriented(ring: np.ndarray, ccw: bool) -> np.ndarray:
    return ring if (_signed_area(ring) > 0) == ccw else ring[::-1].copy()


def _inside(points: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon test for many points at once."""
    x, y = points[:, 0:1], points[:, 1:2]
    ax, ay = ring[:, 0], ring[:, 1]
    bx, by = np.roll(ax, -1), np.roll(ay, -1)
    crosses = (ay > y) != (by > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = ax + (y - ay) * (bx - ax) / (by - ay)
    return np.count_nonzero(crosses & (x < xint), axis=1) % 2 == 1


def _simplify(ring: np.ndarray, tolerance: float) -> np.ndarray:
    """Drop vertices closer than ``tolerance`` to the chord of their neighbours, flattest first.

    Font curves arrive densely sampled; every reflex vertex left on a concave curve costs one more convex piece,
    so letters are simplified to the tolerance below which no one can see the difference at 4 mm per pixel.
    """
    pts = ring.copy()
    while len(pts) > 3:
        prev, nxt = np.roll(pts, 1, axis=0), np.roll(pts, -1, axis=0)
        chord = nxt - prev
        length = np.maximum(np.hypot(chord[:, 0], chord[:, 1]), 1e-15)
        dist = np.abs(chord[:, 0] * (pts[:, 1] - prev[:, 1]) - chord[:, 1] * (pts[:, 0] - prev[:, 0])) / length
        i = int(np.argmin(dist))
        if dist[i] >= tolerance:
            break
        pts = np.delete(pts, i, axis=0)
    return pts


def _fit(rings: Rings, sx: float, sy: float) -> Rings:
    """Stretch rings so the outer ring's bounding box is exactly [-sx/2, sx/2] x [-sy/2, sy/2]."""
    lo, hi = rings[0].min(axis=0), rings[0].max(axis=0)
    scale = np.array([sx, sy]) / (hi - lo)
    return [(r - (lo + hi) / 2) * scale for r in rings]


def _triangulate(rings: Rings) -> tuple[np.ndarray, np.ndarray]:
    """Ear-clip a polygon with holes; returns the stacked points and CCW triangles (m, 3) of point indices."""
    points = np.concatenate(rings).astype(np.float64)
    ends = np.cumsum([len(r) for r in rings]).astype(np.uint32)
    tris = np.asarray(mapbox_earcut.triangulate_float64(points, ends), dtype=np.int64).reshape(-1, 3)
    a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    cw = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) < 0
    tris[cw] = tris[cw][:, ::-1]
    return points, tris


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """The strict 2-D convex hull of `points` (n, 2), counter-clockwise (Andrew's monotone chain)."""
    pts = np.unique(np.round(points, 9), axis=0)
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]

    def half(seq: np.ndarray) -> list[np.ndarray]:
        chain: list[np.ndarray] = []
        for q in seq:
            while len(chain) >= 2 and _cross(chain[-2], chain[-1], q) <= 1e-14:
                chain.pop()
            chain.append(q)
        return chain

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _hull_prism(triangles: np.ndarray) -> Part:
    """One convex piece: the hull of the whole visual mesh seen from above, over its full height. pybullet collides
    a one-object OBJ as its hull, and the original's kitting meshes are such files (``ShapeSpec.hull``)."""
    flat = triangles.reshape(-1, 3)
    ring = _convex_hull(flat[:, :2])
    return _with_z(ring, float(flat[:, 2].min())), _with_z(ring, float(flat[:, 2].max()))


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _convex_pieces(points: np.ndarray, tris: np.ndarray) -> list[np.ndarray]:
    """Hertel-Mehlhorn: merge triangles across shared diagonals while the union stays convex.

    The result has at most four times as many pieces as an optimal convex partition. Long diagonals are tried
    first because removing them tends to leave bigger pieces.
    """
    polys: dict[int, list[int]] = {i: [int(v) for v in t] for i, t in enumerate(tris)}
    owner: dict[tuple[int, int], int] = {}
    for pid, poly in polys.items():
        for a, b in zip(poly, poly[1:] + poly[:1]):
            owner[(a, b)] = pid
    diagonals = {(min(a, b), max(a, b)) for (a, b) in owner if (b, a) in owner}
    order = sorted(diagonals, key=lambda e: -float(np.hypot(*(points[e[0]] - points[e[1]]))))
    eps = 1e-12
    fresh = itertools.count(len(tris))
    for a, b in order:
        x, y = owner.get((a, b)), owner.get((b, a))
        if x is None or y is None or x == y:
            continue
        px, py = polys[x], polys[y]
        ix = px.index(b)
        px_rot = px[ix:] + px[:ix]  # starts at b, ends at a (edge a->b closes the cycle)
        iy = py.index(a)
        py_rot = py[iy:] + py[:iy]  # starts at a, ends at b
        merged = px_rot + py_rot[1:-1]
        # Only the two junction vertices can turn reflex.
        at_a = _cross(points[px_rot[-2]], points[a], points[py_rot[1]])
        at_b = _cross(points[py_rot[-2]], points[b], points[px_rot[1]])
        if at_a < -eps or at_b < -eps:
            continue
        del polys[x], polys[y]
        owner.pop((a, b)), owner.pop((b, a))
        nid = next(fresh)
        polys[nid] = merged
        for u, v in zip(merged, merged[1:] + merged[:1]):
            owner[(u, v)] = nid
    pieces = []
    for poly in polys.values():
        piece = _drop_collinear(points[poly])
        if len(piece) >= 3 and _signed_area(piece) > 1e-10:
            pieces.append(piece)
    return pieces


def _drop_collinear(ring: np.ndarray) -> np.ndarray:
    keep = []
    n = len(ring)
    for i in range(n):
        if abs(_cross(ring[i - 1], ring[i], ring[(i + 1) % n])) > 1e-12:
            keep.append(i)
    return ring[keep]


# --------------------------------------------------------------------------------------------------------------
# 3-D assembly: triangles are (m, 3, 3) arrays, oriented so their normals point out of the solid.


def _orient(tris: np.ndarray, outward: np.ndarray) -> np.ndarray:
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    flip = np.einsum("ij,ij->i", normals, np.broadcast_to(outward, normals.shape)) < 0
    tris = tris.copy()
    tris[flip] = tris[flip][:, ::-1]
    return tris


def _with_z(ring: np.ndarray, z: float) -> np.ndarray:
    return np.column_stack([ring, np.full(len(ring), z)])


def _side_walls(ring: np.ndarray, z0: float, z1: float) -> np.ndarray:
    """Quads along every edge of a ring oriented with the solid on its left."""
    p, q = ring, np.roll(ring, -1, axis=0)
    lo_p, lo_q, hi_p, hi_q = _with_z(p, z0), _with_z(q, z0), _with_z(p, z1), _with_z(q, z1)
    tris = np.concatenate([np.stack([lo_p, lo_q, hi_q], axis=1), np.stack([lo_p, hi_q, hi_p], axis=1)])
    d = q - p
    outward = np.column_stack([d[:, 1], -d[:, 0], np.zeros(len(d))])
    return _orient(tris, np.concatenate([outward, outward]))


def _surface(rings: Rings, z0: float, z1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed visual surface of a polygon with holes extruded from z0 to z1, plus the 2-D triangulation it used."""
    rings = [_oriented(r, ccw=(i == 0)) for i, r in enumerate(rings)]
    points, tris = _triangulate(rings)
    flat = points[tris]
    top = _orient(np.concatenate([flat, np.full((*flat.shape[:2], 1), z1)], axis=2), np.array([0.0, 0.0, 1.0]))
    bottom = _orient(np.concatenate([flat, np.full((*flat.shape[:2], 1), z0)], axis=2), np.array([0.0, 0.0, -1.0]))
    walls = [_side_walls(r, z0, z1) for r in rings]
    return np.concatenate([top, bottom, *walls]), points, tris


def _extrude(rings: Rings, z0: float, z1: float) -> Built:
    """Visual surface and convex collision prisms (Hertel-Mehlhorn pieces) of an extruded polygon."""
    triangles, points, tris = _surface(rings, z0, z1)
    return triangles, [(_with_z(piece, z0), _with_z(piece, z1)) for piece in _convex_pieces(points, tris)]


def _wall_segments(r_bottom: float, r_top: float, width: float, height: float, scale: np.ndarray, n: int) -> list[Part]:
    """n convex pieces of a (possibly flared) circular wall of radial ``width``, from z = 0 to ``height``.

    Each piece joins a trapezoid at the bottom radius to one at the top radius, all stretched by ``scale``. An
    annulus or a dish wall gets far fewer pieces this way than from a generic convex partition.
    """
    unit = _circle(n)
    parts: list[Part] = []
    for j in range(n):
        u0, u1 = unit[j], unit[(j + 1) % n]
        bottom = np.array([(r_bottom - width) * u0, r_bottom * u0, r_bottom * u1, (r_bottom - width) * u1]) * scale
        top = np.array([(r_top - width) * u0, r_top * u0, r_top * u1, (r_top - width) * u1]) * scale
        parts.append((_with_z(bottom, 0.0), _with_z(top, height)))
    return parts


def _loft_triangles(bottom: np.ndarray, top: np.ndarray) -> np.ndarray:
    """Closed surface of a convex loft; orientation comes from the solid's centroid since the loft is convex."""
    k = len(bottom)
    fan = [np.stack([np.broadcast_to(ring[0], (k - 2, 3)), ring[1:-1], ring[2:]], axis=1) for ring in (bottom, top)]
    nb, nt = np.roll(bottom, -1, axis=0), np.roll(top, -1, axis=0)
    sides = np.concatenate([np.stack([bottom, nb, nt], axis=1), np.stack([bottom, nt, top], axis=1)])
    tris = np.concatenate([*fan, sides])
    centre = np.concatenate([bottom, top]).mean(axis=0)
    return _orient(tris, tris.mean(axis=1) - centre)


def _box(lo: Sequence[float], hi: Sequence[float]) -> tuple[np.ndarray, Part]:
    rect = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    part = (_with_z(rect, lo[2]), _with_z(rect, hi[2]))
    return _loft_triangles(*part), part


def _lathe(profile: np.ndarray, segments: int, scale: np.ndarray) -> np.ndarray:
    """Revolve an (r, z) boundary traversed counter-clockwise (solid on the left) around the z axis.

    ``scale`` stretches x and y, so a dish can fill a non-square footprint.
    """
    theta = np.linspace(0.0, 2.0 * math.pi, segments + 1)
    c, s = np.cos(theta), np.sin(theta)
    out = []
    for (r0, z0), (r1, z1) in zip(profile[:-1], profile[1:]):
        p00 = np.column_stack([r0 * c[:-1] * scale[0], r0 * s[:-1] * scale[1], np.full(segments, z0)])
        p01 = np.column_stack([r0 * c[1:] * scale[0], r0 * s[1:] * scale[1], np.full(segments, z0)])
        p10 = np.column_stack([r1 * c[:-1] * scale[0], r1 * s[:-1] * scale[1], np.full(segments, z1)])
        p11 = np.column_stack([r1 * c[1:] * scale[0], r1 * s[1:] * scale[1], np.full(segments, z1)])
        tris = np.concatenate([np.stack([p00, p01, p11], axis=1), np.stack([p00, p11, p10], axis=1)])
        mid = (theta[:-1] + theta[1:]) / 2
        dr, dz = r1 - r0, z1 - z0
        outward = np.column_stack([dz * np.cos(mid) / scale[0], dz * np.sin(mid) / scale[1], np.full(segments, -dr)])
        area = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
        tris = _orient(tris, np.concatenate([outward, outward]))
        out.append(tris[area > 1e-14])
    return np.concatenate(out)


def _circle(n: int, radius: float = 1.0) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return radius * np.column_stack([np.cos(t), np.sin(t)])


def _centred(triangles: np.ndarray, parts: list[Part], xy: bool = True) -> tuple[np.ndarray, list[Part]]:
    """Move the origin to the centre of the visual bounding box, the body-frame convention of this module; with
    `xy` False only in height, for a shape whose builder puts its origin where the original's is (the pan)."""
    flat = triangles.reshape(-1, 3)
    shift = -(flat.min(axis=0) + flat.max(axis=0)) / 2
    if not xy:
        shift[:2] = 0.0
    return triangles + shift, [(b + shift, t + shift) for b, t in parts]


# --------------------------------------------------------------------------------------------------------------
# Outlines and builders. Each builder takes the size and returns (visual triangles, convex parts) in any frame;
# ``_centred`` fixes the origin afterwards.


def _glyph_rings(char: str) -> list[Rings]:
    """Outline polygons of one DejaVu Sans Bold glyph, grouped as [outer, *holes] per connected piece."""
    path = TextPath((0, 0), char, size=1.0, prop=_FONT)
    rings: list[np.ndarray] = []
    current: list[np.ndarray] = []
    t = np.linspace(0.0, 1.0, _CURVE_SAMPLES + 1)[1:, None]
    for verts, code in path.iter_segments(curves=True, simplify=False):
        pts = np.asarray(verts, dtype=np.float64).reshape(-1, 2)
        if code == MplPath.MOVETO:
            if len(current) > 2:
                rings.append(np.array(current))
            current = [pts[0]]
        elif code == MplPath.LINETO:
            current.append(pts[0])
        elif code == MplPath.CURVE3:
            p0 = current[-1]
            current.extend((1 - t) ** 2 * p0 + 2 * (1 - t) * t * pts[0] + t**2 * pts[1])
        elif code == MplPath.CURVE4:
            p0 = current[-1]
            current.extend(
                (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * pts[0] + 3 * (1 - t) * t**2 * pts[1] + t**3 * pts[2]
            )
        elif code == MplPath.CLOSEPOLY:
            if len(current) > 2:
                rings.append(np.array(current))
            current = []
    if len(current) > 2:
        rings.append(np.array(current))
    # A repeated closing point would be a zero-length edge.
    rings = [r[:-1] if np.allclose(r[0], r[-1]) else r for r in rings]
    # Nesting depth decides outer (even) versus hole (odd); each hole joins the smallest outer around it.
    depth = [sum(bool(_inside(r[:1], o)[0]) for j, o in enumerate(rings) if j != i) for i, r in enumerate(rings)]
    outers = [i for i, d in enumerate(depth) if d % 2 == 0]
    groups: dict[int, Rings] = {i: [rings[i]] for i in outers}
    for i, d in enumerate(depth):
        if d % 2 == 1:
            around = [o for o in outers if _inside(rings[i][:1], rings[o])[0]]
            groups[min(around, key=lambda o: abs(_signed_area(rings[o])))].append(rings[i])
    return list(groups.values())


def _letter(char: str, glyph_up_x: bool = False) -> Callable[[np.ndarray], Built]:
    """`glyph_up_x`: the glyph turned a quarter clockwise, its up along body +x (the original's T lies so)."""

    def build(size: np.ndarray) -> Built:
        groups = _glyph_rings(char)
        if glyph_up_x:  # (x, y) -> (y, -x): glyph-up (+y) goes to +x, before fitting to the footprint
            groups = [[np.column_stack([r[:, 1], -r[:, 0]]) for r in g] for g in groups]
        every = np.concatenate([g[0] for g in groups])
        lo, hi = every.min(axis=0), every.max(axis=0)
        scale = size[:2] / (hi - lo)
        tris, parts = [], []
        for group in groups:
            fitted = [_simplify((r - (lo + hi) / 2) * scale, _LETTER_TOLERANCE) for r in group]
            t, p = _extrude(fitted, 0.0, size[2])
            tris.append(t)
            parts.extend(p)
        return np.concatenate(tris), parts

    return build


def _flat(outline: Callable[[], Rings]) -> Callable[[np.ndarray], Built]:
    """Builder for a shape that is a 2-D outline (with optional holes) stretched to the footprint and extruded."""

    def build(size: np.ndarray) -> Built:
        return _extrude(_fit(outline(), size[0], size[1]), 0.0, size[2])

    return build


def _rect() -> Rings:
    return [np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])]


def _cross_outline() -> Rings:
    a, w = 3.0, 1.5  # arms half the span wide: the original's cross covers 0.75 of its box (434 px in 0.096 m)
    return [np.array([[w, -a], [w, -w], [a, -w], [a, w], [w, w], [w, a],
                      [-w, a], [-w, w], [-a, w], [-a, -w], [-w, -w], [-w, -a]])]  # fmt: skip


def _diamond() -> Rings:
    # A rhombus with its diagonals on the box axes, as the original's (0.12 x 0.096 m drawn, ``shapes``); it keeps
    # §4's π symmetry because the box is not square.
    return [np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])]


def _regular(n: int, start_deg: float) -> Callable[[], Rings]:
    def outline() -> Rings:
        t = np.deg2rad(start_deg) + np.arange(n) * 2.0 * math.pi / n
        return [np.column_stack([np.cos(t), np.sin(t)])]

    return outline


def _star() -> Rings:
    t = np.arange(10) * math.pi / 5  # a point toward body +x, as the original's star lies
    r = np.where(np.arange(10) % 2 == 0, 1.0, 0.5)  # inner corners at half the radius: the original's area
    return [np.column_stack([r * np.cos(t), r * np.sin(t)])]


def _heart() -> Rings:
    # The trigonometric heart curve, lobes up (+y) and point down, made fuller (sin^1.5, a shallower dip) so it
    # covers 0.71 of its box, as the original's does (437 px in 0.103 x 0.095 m).
    t = np.linspace(0.0, 2.0 * math.pi, 48, endpoint=False)
    x = 16 * np.sign(np.sin(t)) * np.abs(np.sin(t)) ** 1.5
    y = 13 * np.cos(t) - 4 * np.cos(2 * t) - 2 * np.cos(3 * t) - np.cos(4 * t)
    return [np.column_stack([x, y])]


def _flower() -> Rings:
    # Four rounded petals (π/2 symmetry, §4), pinched between petals.
    t = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False)
    r = 0.5 + 0.5 * np.abs(np.cos(2 * t)) ** 0.5
    return [np.column_stack([r * np.cos(t), r * np.sin(t)])]


def _l_shape() -> Rings:
    w = 0.3  # arm width as a fraction of the side: the original's L covers half its box (294 px in 0.096 m)
    return [np.array([[0.0, 0.0], [1.0, 0.0], [1.0, w], [w, w], [w, 1.0], [0.0, 1.0]])]


def _ring() -> Rings:
    # An annulus, hole radius 0.42 of the outer: the original's covers 374 px of a 456 px disc. It collides as its
    # hull (``ShapeSpec.hull``), so the hole needs no collision pieces of its own.
    return [_circle(_CIRCLE_SEGMENTS), _circle(_CIRCLE_SEGMENTS, 0.42)]


def _round() -> Rings:
    return [_circle(_CIRCLE_SEGMENTS)]


def _outline_with_hole(bar: float) -> Callable[[np.ndarray], Built]:
    """Hollow square outline with bars of a fixed width in metres (frame, square)."""

    def build(size: np.ndarray) -> Built:
        x, y = size[0] / 2, size[1] / 2
        outer = np.array([[-x, -y], [x, -y], [x, y], [-x, y]])
        inner = np.array([[-x + bar, -y + bar], [x - bar, -y + bar], [x - bar, y - bar], [-x + bar, y - bar]])
        return _extrude([outer, inner], 0.0, size[2])

    return build


def _three_sided(size: np.ndarray) -> Built:
    """Walls on -x, +x and -y; the +y side is open (see the module docstring for why +y)."""
    x, y, w = size[0] / 2, size[1] / 2, RECTANGLE_BAR
    ring = np.array([[-x, -y], [x, -y], [x, y], [x - w, y], [x - w, -y + w], [-x + w, -y + w], [-x + w, y], [-x, y]])
    return _extrude([ring], 0.0, size[2])


def _dish(rx: float, ry: float, height: float, wall: float, floor: float, flare: float) -> Built:
    """A dish of outer rim radius 1 scaled to (rx, ry), bottom radius ``flare``, a floor and a sloped wall.

    ``wall`` and ``floor`` are in metres (the wall thickness is measured horizontally along x).
    """
    scale = np.array([rx, ry])
    w = wall / rx
    r_bottom, r_top = flare, 1.0
    # Where the inner wall surface meets the top of the floor.
    r_inner_floor = r_bottom - w + (r_top - r_bottom) * floor / height
    profile = np.array([[0.0, 0.0], [r_bottom, 0.0], [r_top, height], [r_top - w, height],
                        [r_inner_floor, floor], [0.0, floor]])  # fmt: skip
    visual = _lathe(profile, _CIRCLE_SEGMENTS, scale)
    floor_ring = _circle(_DISH_COLLISION_SEGMENTS, r_bottom) * scale
    parts = [(_with_z(floor_ring, 0.0), _with_z(floor_ring, floor))]
    return visual, parts + _wall_segments(r_bottom, r_top, w, height, scale, _DISH_COLLISION_SEGMENTS)


def _bowl(size: np.ndarray) -> Built:
    return _dish(size[0] / 2, size[1] / 2, size[2], wall=0.008, floor=0.01, flare=0.7)  # floor: the original's 0.011


def _pan(size: np.ndarray) -> Built:
    """A shallow dish of diameter size_y centred on the origin, plus a handle toward +x that makes up the rest of
    size_x (the original's: dish radius 0.084 m on its link origin, handle to x = 0.208 m)."""
    radius, handle = size[1] / 2, size[0] - size[1]
    if handle <= 0:
        raise ValueError(f"a pan needs size_x > size_y to fit its handle, got {tuple(size)}")
    visual, parts = _dish(radius, radius, size[2], wall=0.006, floor=0.005, flare=0.8)
    half_width, thickness = 0.0125, min(0.01, size[2])
    tris, part = _box((radius - 0.004, -half_width, size[2] - thickness), (radius + handle, half_width, size[2]))
    return np.concatenate([visual, tris]), parts + [part]


# Shapes whose builder places the origin (in x and y) where the original's mesh has it, instead of the box centre.
_OWN_ORIGIN = frozenset({"pan"})


def _container(size: np.ndarray) -> Built:
    x, y, h, w, f = size[0] / 2, size[1] / 2, size[2], _CONTAINER_WALL, _CONTAINER_FLOOR
    boxes = [
        ((-x, -y, 0.0), (x, -y + w, h)),
        ((-x, y - w, 0.0), (x, y, h)),
        ((-x, -y + w, 0.0), (-x + w, y - w, h)),
        ((x - w, -y + w, 0.0), (x, y - w, h)),
        ((-x + w, -y + w, 0.0), (x - w, y - w, f)),
    ]
    built = [_box(lo, hi) for lo, hi in boxes]
    return np.concatenate([t for t, _ in built]), [p for _, p in built]


def _pallet(size: np.ndarray) -> Built:
    """Deck boards running along x on three stringers running along y (a real pallet's layout)."""
    x, y, h = size[0] / 2, size[1] / 2, size[2]
    deck = min(_PALLET_DECK, h / 2)
    n = _PALLET_BOARDS
    board = size[1] / (n + 0.8 * (n - 1))  # gaps 80 % of a board: the original's covers 0.69 of its box
    pitch = (size[1] - board) / (n - 1)
    boxes = [((-x, -y + i * pitch, h - deck), (x, -y + i * pitch + board, h)) for i in range(n)]
    s = min(_PALLET_STRINGER, size[0] / 5)
    boxes += [((cx - s / 2, -y, 0.0), (cx + s / 2, y, h - deck)) for cx in (-x + s / 2, 0.0, x - s / 2)]
    built = [_box(lo, hi) for lo, hi in boxes]
    return np.concatenate([t for t, _ in built]), [p for _, p in built]


_BUILDERS: dict[str, Callable[[np.ndarray], Built]] = {
    **{f"letter {c}": _letter(c) for c in "AEGVMR"},
    "letter T": _letter("T", glyph_up_x=True),
    "block": _flat(_rect),
    "shorter block": _flat(_rect),
    "cross": _flat(_cross_outline),
    "diamond": _flat(_diamond),
    "triangle": _flat(_regular(3, -90.0)),  # a corner toward -y, as the original's
    "flower": _flat(_flower),
    "heart": _flat(_heart),
    "hexagon": _flat(_regular(6, 90.0)),  # corners up and down, as the original's (0.0935 x 0.108 m)
    "pentagon": _flat(_regular(5, -90.0)),  # a corner toward -y, as the original's
    "star": _flat(_star),
    "L-shaped block": _flat(_l_shape),
    "ring": _flat(_ring),
    "round": _flat(_round),
    "bowl": _bowl,
    "frame": _outline_with_hole(_FRAME_BAR),
    "container": _container,
    "square": _outline_with_hole(_SQUARE_BAR),
    "pallet": _pallet,
    "pan": _pan,
    "small block": _flat(_rect),
    "three-sided rectangle": _three_sided,
    "line": _flat(_rect),
}


# --------------------------------------------------------------------------------------------------------------
# Files


def write_atomic(path: Path, data: bytes) -> None:
    """Write through a temporary file in the same folder and ``os.replace`` it into place.

    Readers in other processes then see either no file or a complete one, never a half-written one.
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def texture_window(name: str, xy: np.ndarray) -> np.ndarray:
    """(u, v) texture coordinates of body-frame points `xy` (n x 2, over the drawn box -0.5..0.5) of shape `name`:
    the image column is u, and the row is 1 - v, since pybullet puts v = 0 on the image's bottom row."""
    column, row = TEXTURE_WINDOW.get(name, BOX_WINDOW)
    design = np.column_stack([np.ones(len(xy)), xy])
    return np.column_stack([design @ np.asarray(column), 1.0 - design @ np.asarray(row)])


def _visual_obj(triangles: np.ndarray, name: str) -> str:
    """Wavefront OBJ with shared positions, top-down planar UVs (the shape's texture window) and one flat normal
    per face."""
    flat = triangles.reshape(-1, 3)
    positions, index = np.unique(np.round(flat, 9), axis=0, return_inverse=True)
    index = index.reshape(-1, 3) + 1
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    uv = texture_window(name, positions[:, :2] / (hi[:2] - lo[:2]))  # the origin is the body frame's (the pan's dish)
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
    lines = [f"# midas procedural asset: {name}, {len(triangles)} triangles"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in positions]
    lines += [f"vt {u:.5f} {v:.5f}" for u, v in uv]
    lines += [f"vn {x:.5f} {y:.5f} {z:.5f}" for x, y, z in normals]
    lines += [f"f {a}/{a}/{n} {b}/{b}/{n} {c}/{c}/{n}" for n, (a, b, c) in enumerate(index, start=1)]
    return "\n".join(lines) + "\n"


def _collision_obj(parts: list[Part], half: tuple[float, float, float]) -> str:
    """One OBJ object per convex piece; pybullet turns such a file into a compound of convex hulls."""
    lines = [f"# half_extents {half[0]:.9f} {half[1]:.9f} {half[2]:.9f}"]
    base = 1
    for i, (bottom, top) in enumerate(parts):
        lines.append(f"o part{i}")
        lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in np.concatenate([bottom, top])]
        k = len(bottom)
        lines.append("f " + " ".join(str(base + j) for j in reversed(range(k))))
        lines.append("f " + " ".join(str(base + k + j) for j in range(k)))
        lines += [f"f {base + j} {base + (j + 1) % k} {base + k + (j + 1) % k} {base + k + j}" for j in range(k)]
        base += 2 * k
    return "\n".join(lines) + "\n"


def _read_collision_obj(path: Path) -> tuple[tuple[np.ndarray, ...], tuple[float, float, float]]:
    parts: list[list[list[float]]] = []
    half = (0.0, 0.0, 0.0)
    for line in path.read_text().splitlines():
        if line.startswith("# half_extents"):
            hx, hy, hz = (float(v) for v in line.split()[2:5])
            half = (hx, hy, hz)
        elif line.startswith("o "):
            parts.append([])
        elif line.startswith("v "):
            parts[-1].append([float(v) for v in line.split()[1:4]])
    return tuple(np.array(p, dtype=np.float64) for p in parts), half
