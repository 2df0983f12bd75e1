"""Tests of the procedural asset library: the §4 encyclopedias, the generated geometry, textures and pybullet use."""

from __future__ import annotations

import colorsys
import math
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from matplotlib.font_manager import FontProperties
from matplotlib.path import Path as MplPath
from matplotlib.textpath import TextPath
from PIL import Image

from midas.bench.assets import (
    SHAPES,
    TEXTURES,
    build_geometry,
    cache_dir,
    get_shape,
    get_texture,
    meshes,
    shapes,
    texture_file,
    textures,
)


@pytest.fixture(autouse=True)
def _tmp_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("MIDAS_CACHE", str(tmp_path))
    return tmp_path


# ---------------------------------------------------------------------------------------------------------- helpers


def _read_obj(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 3) and triangles (m, 3) (0-based position indices) of a visual OBJ."""
    verts, faces = [], []
    for line in Path(path).read_text().splitlines():
        if line.startswith("v "):
            verts.append([float(v) for v in line.split()[1:4]])
        elif line.startswith("f "):
            faces.append([int(c.split("/")[0]) - 1 for c in line.split()[1:]])
    return np.array(verts), np.array(faces)


def _hull_size(points: np.ndarray) -> int:
    """Number of vertices of the strict 2-D convex hull (Andrew's monotone chain; collinear points excluded)."""
    pts = sorted({(round(x, 9), round(y, 9)) for x, y in points})

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        chain: list[tuple[float, float]] = []
        for q in seq:
            while len(chain) >= 2:
                (ox, oy), (ax, ay) = chain[-2], chain[-1]
                if (ax - ox) * (q[1] - oy) - (ay - oy) * (q[0] - ox) > 1e-14:
                    break
                chain.pop()
            chain.append(q)
        return chain

    return len(half(pts)[:-1] + half(pts[::-1])[:-1])


def _levels(part: np.ndarray) -> list[np.ndarray]:
    zs = np.unique(np.round(part[:, 2], 9))
    return [part[np.isclose(part[:, 2], z, atol=1e-8), :2] for z in zs]


def _inside_part(point: tuple[float, float], part: np.ndarray) -> bool:
    """Is a 2-D point strictly inside the footprint (top level) of a convex prism part?"""
    ring = _levels(part)[-1]
    centre = ring.mean(axis=0)
    order = np.argsort(np.arctan2(ring[:, 1] - centre[1], ring[:, 0] - centre[0]))
    ring = ring[order]
    edges = np.roll(ring, -1, axis=0) - ring
    rel = np.asarray(point) - ring
    return bool(np.all(edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0] > 1e-12))


def _area(ring: np.ndarray) -> float:
    centre = ring.mean(axis=0)
    ring = ring[np.argsort(np.arctan2(ring[:, 1] - centre[1], ring[:, 0] - centre[0]))]
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)))


def _top_cap(path: str) -> np.ndarray:
    """2-D triangles (m, 3, 2) of the visual mesh's upward face at the top of the object."""
    verts, faces = _read_obj(path)
    tris = verts[faces]
    top = np.all(np.isclose(tris[:, :, 2], verts[:, 2].max()), axis=1)
    return tris[top][:, :, :2]


LETTERS = [n for n in SHAPES if n.startswith("letter ")]


# ---------------------------------------------------------------------------------------------------------- shapes


def test_shape_table_matches_spec() -> None:
    assert len(SHAPES) == 29
    assert list(SHAPES)[:7] == ["letter A", "letter E", "letter G", "letter T", "letter V", "letter M", "letter R"]
    assert SHAPES["letter M"].size_low == (0.136, 0.136, 0.034)
    assert SHAPES["block"].symmetry == pytest.approx(math.pi / 4)
    assert SHAPES["triangle"].symmetry == pytest.approx(2 * math.pi / 3)
    assert SHAPES["star"].symmetry == pytest.approx(2 * math.pi / 5)
    assert SHAPES["ring"].symmetry == 0.0 and SHAPES["round"].symmetry is None
    assert SHAPES["hexagon"].size_low == (0.128, 0.128, 0.032) and SHAPES["hexagon"].size_high == (0.144, 0.144, 0.036)
    assert {n for n, s in SHAPES.items() if s.profile == "square"} == {
        "block", "shorter block", "pallet", "frame", "container", "square"
    }  # fmt: skip
    assert {n for n, s in SHAPES.items() if s.profile == "circle"} == {"bowl", "ring", "round", "pan"}
    assert {n for n, s in SHAPES.items() if s.hollow} == {"frame", "square"}
    assert SHAPES["frame"].novel_name == ("zone",)
    assert {n for n, s in SHAPES.items() if s.kind == "sweep"} == {"small block", "three-sided rectangle", "line"}


def test_shape_sets() -> None:
    sizes = [len(s) for s in (shapes.TRAIN_DRAGGED, shapes.TRAIN_ASYMMETRIC, shapes.TRAIN_BASE,
                              shapes.DEFAULT_DRAGGED, shapes.DEFAULT_BASE)]  # fmt: skip
    assert sizes == [14, 8, 4, 19, 6]
    assert set(shapes.ROTATION_SHAPES) == set(shapes.TRAIN_ASYMMETRIC) | {"letter R"}
    assert set(shapes.L3_DRAGGED) == {"letter R", "diamond", "hexagon", "round", "star"}
    assert set(shapes.L3_BASE) == {"pallet", "pan"}
    assert set(shapes.TRAIN_ASYMMETRIC) <= set(shapes.TRAIN_DRAGGED) <= set(shapes.DEFAULT_DRAGGED)
    every = (shapes.TRAIN_DRAGGED + shapes.TRAIN_BASE + shapes.DEFAULT_DRAGGED + shapes.DEFAULT_BASE
             + shapes.L3_DRAGGED + shapes.L3_BASE + shapes.ROTATION_SHAPES)  # fmt: skip
    assert set(every) <= set(SHAPES)


def test_get_shape_aliases_and_errors() -> None:
    assert get_shape("cube") is SHAPES["block"]
    assert get_shape("L-shape") is SHAPES["L-shaped block"]
    with pytest.raises(KeyError, match="letter A"):
        get_shape("dodecahedron")


def test_sample_size_in_range_and_proportional() -> None:
    rng = np.random.default_rng(0)
    for spec in SHAPES.values():
        for _ in range(20):
            size = spec.sample_size(rng)
            assert size.shape == (3,) and size.dtype == np.float64
            assert np.all(size >= np.array(spec.size_low) - 1e-12) and np.all(size <= np.array(spec.size_high) + 1e-12)
    hexagon = SHAPES["hexagon"].sample_size(rng)
    assert hexagon[0] == hexagon[1]


# ---------------------------------------------------------------------------------------------------------- geometry


@pytest.mark.parametrize("name", list(SHAPES))
def test_every_shape_builds_to_size_with_convex_parts(name: str) -> None:
    spec = SHAPES[name]
    for nominal in {spec.size_low, spec.size_high}:
        size = tuple(spec.drawn_size(nominal))  # what the world builds
        geometry = build_geometry(name, size)
        verts, faces = _read_obj(geometry.visual_path)
        extent = verts.max(axis=0) - verts.min(axis=0)
        assert np.allclose(extent, size, atol=1e-3), (name, extent, size)
        centre = (verts.max(axis=0) + verts.min(axis=0)) / 2
        assert np.allclose(centre[2], 0.0, atol=1e-6)
        if name != "pan":  # the pan's origin is its dish's centre (test_pan_handle_and_dish_lie_as_the_originals)
            assert np.allclose(centre, 0.0, atol=1e-6)  # origin at the box centre
        assert np.allclose(geometry.half_extents, np.array(size) / 2, atol=5e-4)
        assert len(faces) <= 2000
        assert 1 <= len(geometry.collision_parts) <= 30
        union = np.concatenate(geometry.collision_parts)
        assert np.all(np.abs(union - centre) <= np.array(geometry.half_extents) + 1e-7)
        assert np.allclose(union.max(axis=0) - union.min(axis=0), size, atol=1e-3)  # nothing missing either
        for part in geometry.collision_parts:
            levels = _levels(part)
            # A convex loft: two horizontal convex polygons, every vertex on its level's hull.
            assert len(levels) == 2
            for ring in levels:
                assert len(ring) >= 3 and _hull_size(ring) == len(ring)


def test_pan_handle_and_dish_lie_as_the_originals() -> None:
    """The original's pan (benchmarks/shape_frames.py --bases, rays down on twin scenes) has its dish, 0.084 m in
    radius, centred on its link origin and its handle along body +x to 0.208 m: so midas's, and an object put at a
    pan's origin lands in the middle of its dish."""
    spec = SHAPES["pan"]
    verts, _ = _read_obj(build_geometry("pan", tuple(spec.drawn_size(spec.size_low))).visual_path)
    assert verts[:, 0].min() == pytest.approx(-0.0845, abs=1e-3) and verts[:, 0].max() == pytest.approx(
        0.2075, abs=2e-3
    )
    assert verts[:, 1].min() == pytest.approx(-0.0845, abs=1e-3) and verts[:, 1].max() == pytest.approx(
        0.0845, abs=1e-3
    )
    handle = verts[verts[:, 0] > 0.09]
    assert np.abs(handle[:, 1]).max() < 0.02  # only the handle reaches past the rim, and only along +x


def test_bowl_is_a_dish() -> None:
    geometry = build_geometry("bowl", SHAPES["bowl"].size_high)
    assert len(geometry.collision_parts) <= 20
    # The middle of the bowl is open above its floor: no part reaches up there.
    covering = [q for q in geometry.collision_parts if _inside_part((0.0, 0.0), q)]
    assert covering and max(q[:, 2].max() for q in covering) < -geometry.half_extents[2] + 0.015  # floor 0.01 m


@pytest.mark.parametrize("name", [n for n, s in SHAPES.items() if s.hull])
def test_kit_shapes_collide_as_the_hull_of_what_is_drawn(name: str) -> None:
    """One convex piece whose outline is the hull of the visible top face: it covers every drawn point and is no
    larger than the hull (pybullet's view of the original's one-object kitting meshes)."""
    geometry = build_geometry(name, SHAPES[name].size_high)
    cap = _top_cap(geometry.visual_path)
    assert len(geometry.collision_parts) == 1
    (part,) = geometry.collision_parts
    top = _levels(part)[-1]
    assert _hull_size(top) == len(top) and _hull_size(cap.reshape(-1, 2)) == len(top)
    ab, ac = cap[:, 1] - cap[:, 0], cap[:, 2] - cap[:, 0]
    cap_area = 0.5 * np.abs(ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0]).sum()
    assert _area(top) >= cap_area * (1 - 1e-4)
    for centroid in cap.mean(axis=1):
        assert _inside_part(tuple(centroid), part)


def test_collision_follows_the_outline_for_the_other_shapes() -> None:
    """Bases keep their real outline: a frame's hole and a bowl's hollow are not filled."""
    frame = build_geometry("frame", SHAPES["frame"].size_high)
    assert len(frame.collision_parts) > 1 and not any(_inside_part((0.0, 0.0), q) for q in frame.collision_parts)
    assert not SHAPES["block"].hull and not SHAPES["bowl"].hull


@pytest.mark.parametrize("char", ["A", "R"])
def test_letter_counter_is_drawn_as_a_hole_and_collides_as_solid(char: str) -> None:
    """The centre of the glyph's counter, taken straight from the font, is a hole in the drawn mesh but inside the
    collision hull: suction there picks the letter, as on the original."""
    polygons = TextPath((0, 0), char, size=1.0, prop=FontProperties(family="DejaVu Sans", weight="bold")).to_polygons()
    assert len(polygons) == 2
    outer, hole = sorted(polygons, key=lambda ring: -_area(np.asarray(ring)))
    lo, hi = outer.min(axis=0), outer.max(axis=0)
    size = SHAPES[f"letter {char}"].size_high
    centre = (hole.mean(axis=0) - (lo + hi) / 2) / (hi - lo) * np.array(size[:2])
    # The point really lies within the letter's outer outline, so only a hole can leave it uncovered.
    assert MplPath((outer - (lo + hi) / 2) / (hi - lo) * np.array(size[:2])).contains_point(tuple(centre))
    geometry = build_geometry(f"letter {char}", size)
    cap = _top_cap(geometry.visual_path)
    assert not any(MplPath(tri[:, :2]).contains_point(tuple(centre)) for tri in cap)
    assert any(_inside_part(tuple(centre), q) for q in geometry.collision_parts)


def _covered(name: str, points: dict[str, tuple[float, float]]) -> dict[str, bool]:
    """Which of `points` (fractions of the drawn half-extents) the drawn top face covers."""
    geometry = build_geometry(name, SHAPES[name].size_high)
    cap = _top_cap(geometry.visual_path)
    half = np.asarray(SHAPES[name].visible[:2]) / 2
    return {k: any(MplPath(tri[:, :2]).contains_point(tuple(np.asarray(pt) * half)) for tri in cap)
            for k, pt in points.items()}  # fmt: skip


def test_the_letter_t_lies_as_the_originals_mesh_its_crossbar_on_plus_x() -> None:
    """At one yaw a T lies as the original's (benchmarks/shape_frames.py): its crossbar along body +x, so the
    bar's ends at (+x, +-y) are drawn and the stem's sides at (-x, +-y) are not; the other letters read upright."""
    t = _covered("letter T", {"bar +y": (0.95, 0.9), "bar -y": (0.95, -0.9), "stem": (-0.6, 0.0),
                              "beside the stem +y": (-0.6, 0.7), "beside the stem -y": (-0.6, -0.7)})  # fmt: skip
    assert t == {"bar +y": True, "bar -y": True, "stem": True, "beside the stem +y": False, "beside the stem -y": False}
    v = _covered("letter V", {"arm tops": (0.85, 0.85), "foot": (0.0, -0.85), "beside the foot": (0.95, -0.95)})
    assert v == {"arm tops": True, "foot": True, "beside the foot": False}  # the V's point at body -y: upright


@pytest.mark.parametrize("name", ["triangle", "pentagon"])
def test_triangle_and_pentagon_have_a_corner_toward_minus_y(name: str) -> None:
    """As the original's meshes: a corner on body -y, so the face is narrow there and wide on +y (a flat side:
    an odd polygon's side faces its corner)."""
    side = _covered(name, {"-y corner": (0.0, -0.95), "-y wide": (0.9, -0.95), "+y wide": (0.9, 0.95)})
    assert side == {"-y corner": True, "-y wide": False, "+y wide": True}


def test_the_star_has_a_point_toward_plus_x() -> None:
    """As the original's star: one point on body +x (the face reaches the +x edge on the axis only), two on -x."""
    star = _covered("star", {"+x point": (0.95, 0.0), "+x above": (0.95, 0.6), "+x below": (0.95, -0.6),
                             "-x arm": (-0.95, 0.6)})  # fmt: skip
    assert star == {"+x point": True, "+x above": False, "+x below": False, "-x arm": True}


def test_three_sided_rectangle_is_open_on_plus_y() -> None:
    geometry = build_geometry("three-sided rectangle", (0.2, 0.2, 0.003))
    probes = {"-x": (-0.095, 0.0), "+x": (0.095, 0.0), "-y": (0.0, -0.095), "+y": (0.0, 0.095)}
    hit = {side: any(_inside_part(pt, q) for q in geometry.collision_parts) for side, pt in probes.items()}
    assert hit == {"-x": True, "+x": True, "-y": True, "+y": False}


def test_cache_on_disk_and_in_memory(_tmp_cache: Path) -> None:
    first = build_geometry("letter G", (0.144, 0.144, 0.036))
    assert Path(first.visual_path).parent == _tmp_cache / "assets" == cache_dir()
    assert build_geometry("letter G", (0.14400004, 0.144, 0.036)) is first  # same 0.1 mm key
    mtime = Path(first.collision_path).stat().st_mtime_ns
    meshes._cached_geometry.cache_clear()
    again = build_geometry("letter G", (0.144, 0.144, 0.036))
    assert Path(again.collision_path).stat().st_mtime_ns == mtime  # read back, not rebuilt
    assert all(np.allclose(a, b) for a, b in zip(first.collision_parts, again.collision_parts))
    assert not list(_tmp_cache.rglob("*.tmp"))


def test_bad_size_rejected() -> None:
    with pytest.raises(ValueError):
        build_geometry("block", (0.07, 0.07))
    with pytest.raises(ValueError):
        build_geometry("block", (0.07, -0.07, 0.07))


# ---------------------------------------------------------------------------------------------------------- textures

SPEC_RGB = {
    "blue": (0.306, 0.475, 0.655), "red": (1.0, 0.341, 0.349), "green": (0.349, 0.663, 0.310),
    "orange": (0.949, 0.557, 0.169), "yellow": (0.929, 0.788, 0.282), "purple": (0.690, 0.478, 0.631),
    "pink": (1.0, 0.616, 0.655), "cyan": (0.463, 0.718, 0.698), "olive": (0.502, 0.502, 0.0),
}  # fmt: skip


def test_texture_counts_and_order() -> None:
    assert len(TEXTURES) == 82
    base = [TEXTURES[n] for n in textures.BASE_ORDER]
    dark = [t for t in TEXTURES.values() if t.dark]
    assert len(base) == 49 and len(dark) == 33 and not any(t.dark for t in base)
    kinds = [t.kind for t in base]
    counts = [kinds.count(k) for k in ("image", "stripe", "polka dot", "swirl", "paisley", "color")]
    assert counts == [10, 10, 10, 5, 5, 9]
    assert kinds == sorted(kinds, key=["image", "stripe", "polka dot", "swirl", "paisley", "color"].index)
    dark_kinds = [t.kind for t in dark]
    assert [dark_kinds.count(k) for k in ("stripe", "polka dot", "swirl", "color")] == [10, 10, 5, 8]
    assert list(TEXTURES)[:49] == list(textures.BASE_ORDER)
    assert textures.BASE_ORDER[10] == "red and yellow stripe" and textures.BASE_ORDER[-1] == "olive"
    assert "dark olive" not in TEXTURES and "dark red paisley" not in TEXTURES
    with pytest.raises(KeyError, match="red and yellow stripe"):
        get_texture("mauve")


def test_flat_colours_exact_and_dark_is_value_minus_03() -> None:
    for name, rgb in SPEC_RGB.items():
        assert TEXTURES[name].rgb == rgb and TEXTURES[name].image() is None
        if name == "olive":
            continue
        h, s, v = colorsys.rgb_to_hsv(*rgb)
        dh, ds, dv = colorsys.rgb_to_hsv(*TEXTURES[f"dark {name}"].rgb)
        assert dv == pytest.approx(max(v - 0.3, 0.0)) and dh == pytest.approx(h) and ds == pytest.approx(s)


def test_texture_sets() -> None:
    sets = [textures.COLOR_SET_1, textures.COLOR_SET_2, textures.T6_TRAIN, textures.T6_L2, textures.NEVER_IN_TRAIN,
            textures.DEFAULT_DRAGGED, textures.DEFAULT_BASE, textures.T6_DEFAULT_DRAGGED]  # fmt: skip
    assert [len(s) for s in sets] == [19, 20, 24, 28, 10, 24, 25, 66]
    for named in sets:
        assert len(set(named)) == len(named) and set(named) <= set(TEXTURES)
    trained = set(textures.COLOR_SET_1) | set(textures.COLOR_SET_2) | set(textures.T6_TRAIN)
    assert not set(textures.NEVER_IN_TRAIN) & trained
    # The two training sets and the never-trained ten split the 49 base entries exactly.
    assert sorted(textures.COLOR_SET_1 + textures.COLOR_SET_2 + textures.NEVER_IN_TRAIN) == sorted(textures.BASE_ORDER)
    assert textures.DEFAULT_DRAGGED[-1] == "red and purple polka dot"
    for t6 in (textures.T6_TRAIN, textures.T6_L2, textures.T6_DEFAULT_DRAGGED):
        assert sum(TEXTURES[n].dark for n in t6) * 2 == len(t6)
        assert all(f"dark {n}" in t6 for n in t6 if not TEXTURES[n].dark)


@pytest.mark.parametrize("name", [n for n, t in TEXTURES.items() if t.kind != "color"])
def test_texture_images(name: str) -> None:
    spec = TEXTURES[name]
    image = spec.image()
    assert image is not None and image.shape == (256, 256, 3) and image.dtype == np.uint8
    assert image.std() > 10  # a pattern, not a flat fill
    for word in spec.colors:
        rgb = textures.darken(SPEC_RGB[word]) if spec.dark else SPEC_RGB[word]
        exact = np.round(np.array(rgb) * 255).astype(np.uint8)
        assert np.all(image == exact, axis=-1).mean() > 0.05, (name, word)  # present, and not just a speck


def test_texture_layouts_are_the_originals() -> None:
    """SCENE_VERSION 6's facts of the original's images (textures.py's docstring): these decide how many stripes
    or dots an object shows through its window."""
    red, yellow, purple = (np.round(np.array(SPEC_RGB[c]) * 255).astype(np.uint8) for c in ("red", "yellow", "purple"))
    stripe = get_texture("red and yellow stripe").image()
    assert (stripe == stripe[:1]).all()  # vertical: every row the same
    is_red = np.all(stripe[0] == red, axis=-1)
    assert is_red[0] and np.count_nonzero(is_red[1:] != is_red[:-1]) == 19  # 20 stripes, red first
    dots = get_texture("yellow and purple polka dot").image()
    on_dot, on_ground = np.all(dots == yellow, axis=-1), np.all(dots == purple, axis=-1)
    assert 0.17 < on_dot.mean() < 0.23 and on_dot.mean() + on_ground.mean() == 1.0  # first-colour dots, 20%
    checker = get_texture("checkerboard").image().mean(axis=-1)
    centres = [int(256 * (k + 0.5) / 6) for k in range(6)]
    light = checker[np.ix_(centres, centres)] > 128
    assert light[0, 0] and (light == ((np.add.outer(range(6), range(6)) % 2) == 0)).all()  # 6 x 6, light corner
    rainbow = get_texture("rainbow").image().astype(int)
    assert (rainbow == rainbow[:, :1]).all()  # one colour per row
    assert rainbow[0].tolist()[0] == [255, 0, 199] and rainbow[-1, 0, 0] == 255 and rainbow[-1, 0, 1] == 0
    swirl = np.all(get_texture("red swirl").image() == red, axis=-1)
    theta = np.linspace(0, 2 * np.pi, 3600, endpoint=False)
    ring = swirl[(128 + 90 * np.sin(theta)).astype(int), (128 + 90 * np.cos(theta)).astype(int)]
    starts = np.flatnonzero(ring & ~np.roll(ring, 1))
    ends = np.flatnonzero(~ring & np.roll(ring, 1))
    runs = (ends - starts[0]) % 3600 - (starts - starts[0]) % 3600
    assert np.count_nonzero(runs > 60) == 12  # 12 arms (runs over 6 degrees: a pixel's jag is no arm)
    lace = get_texture("red paisley").image()
    assert 0.3 < np.all(lace == red, axis=-1).mean() < 0.7  # the colour is the ground, the lace is light


@pytest.mark.parametrize("shape", ["letter T", "heart", "star", "container", "block", "pan"])
def test_a_shape_shows_its_texture_window_in_pybullet(shape: str) -> None:
    """The window the mesh's UVs give is what pybullet draws: a probe texture that encodes its own pixel, an unlit
    render from above and benchmarks/texture_scale.py's fit give back the table's coefficients, at any yaw."""
    from benchmarks.texture_scale import probe_texture, uv_map

    size = SHAPES[shape].drawn_size(SHAPES[shape].size_low)  # what the world builds for an object of that size
    geometry = build_geometry(shape, size)
    client = p.connect(p.DIRECT)
    try:
        vis = p.createVisualShape(p.GEOM_MESH, fileName=geometry.visual_path, physicsClientId=client)
        yaw = 0.7
        body = p.createMultiBody(0, -1, vis, basePosition=(0.5, 0.0, size[2] / 2),
                                 baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)), physicsClientId=client)  # fmt: skip
        window = uv_map(client, body, np.array([0.5, 0.0]), yaw, size, probe_texture(client))
    finally:
        p.disconnect(client)
    assert window is not None
    for axis, want in zip(("column", "row"), shapes.TEXTURE_WINDOW[shape]):
        assert window[axis]["kept"] > 0.9
        np.testing.assert_allclose(window[axis]["coef"], want, atol=0.02, err_msg=f"{shape} {axis}")


def test_texture_file_writes_png_once(_tmp_cache: Path) -> None:
    assert texture_file("red") is None
    path = texture_file("tiger")
    assert path is not None and Path(path).is_relative_to(_tmp_cache)
    assert np.array_equal(np.asarray(Image.open(path).convert("RGB")), get_texture("tiger").image())
    mtime = Path(path).stat().st_mtime_ns
    assert texture_file("tiger") == path and Path(path).stat().st_mtime_ns == mtime


# ---------------------------------------------------------------------------------------------------------- pybullet


def test_letter_drops_and_rests_in_pybullet() -> None:
    size = SHAPES["letter A"].size_high
    geometry = build_geometry("letter A", size)
    client = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -9.8, physicsClientId=client)
        p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client), physicsClientId=client)
        col = p.createCollisionShapeArray(
            shapeTypes=[p.GEOM_MESH], fileNames=[geometry.collision_path], physicsClientId=client
        )
        vis = p.createVisualShape(p.GEOM_MESH, fileName=geometry.visual_path, physicsClientId=client)
        assert col >= 0 and vis >= 0
        body = p.createMultiBody(0.1, col, vis, basePosition=(0.0, 0.0, 0.1), physicsClientId=client)
        assert len(p.getCollisionShapeData(body, -1, physicsClientId=client)) == len(geometry.collision_parts)
        tex = p.loadTexture(texture_file("red and yellow stripe"), physicsClientId=client)
        assert tex >= 0
        p.changeVisualShape(body, -1, textureUniqueId=tex, physicsClientId=client)
        for _ in range(480):
            p.stepSimulation(physicsClientId=client)
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
        assert pos[2] == pytest.approx(size[2] / 2, abs=3e-3)
        assert np.allclose(p.getEulerFromQuaternion(orn)[:2], 0.0, atol=0.02)
    finally:
        p.disconnect(client)
