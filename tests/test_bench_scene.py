"""Scene facts measured on the original VIMA-Bench (VIMABench 97e0af1, issue 21): the ground band around the
plate, brightness, base heights and the sweep prompt images. Each number here was read off the original."""

import numpy as np
import pytest

from midas.bench.assets import get_shape, get_texture
from midas.bench.env import MidasEnv
from midas.bench.world import World
from midas.contract import EVAL_SEED_BASE


@pytest.fixture(scope="module")
def world():
    w = World()
    yield w
    w.close()


def test_the_ground_frames_the_plate_as_in_the_original():
    """The original's top view shows the plate on rows 1-125 and columns 3-253 (1393 ground pixels, id 0), its
    front view 10429 ground pixels with the plate on rows 35-123; the table renders at 47 and the ground at 239."""
    env = MidasEnv("visual_manipulation", "L1")
    try:
        obs, _ = env.reset(seed=EVAL_SEED_BASE + 3)
    finally:
        env.close()
    top, front = obs["segm"]["top"], obs["segm"]["front"]
    assert int((top == 0).sum()) == 1393
    ground = np.ones_like(top, dtype=bool)
    ground[1:126, 3:254] = False
    assert np.array_equal(top == 0, ground)
    rows = np.where((front >= 1).any(1))[0]
    assert (rows[0], rows[-1]) == (35, 123) and int((front == 0).sum()) > 10_000
    for view in ("top", "front"):
        rgb, seg = obs["rgb"][view], obs["segm"][view]
        assert np.all(rgb[:, seg == 1] == 47) and np.all(rgb[:, seg == 0] == 239), view


def test_a_flat_colour_renders_as_bright_as_in_the_original(world):
    """A red block's top face is RGB (239, 81, 83) in the original's top view: 0.94 of its colour."""
    world.reset()
    block = world.spawn(get_shape("block"), get_texture("red"), np.array([0.07, 0.07, 0.07]), (0.5, 0.0), 0.0)
    rgb, seg = world.render("top")
    mean = rgb[:, seg == block.body_id].mean(1)
    assert mean == pytest.approx([239, 81, 83], abs=3)


def _top_heights(world: World, body: int) -> np.ndarray:
    lo, hi = world.aabb(body)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 60), np.linspace(lo[1], hi[1], 60))
    ids, zs = world.rays_down(np.stack([gx.ravel(), gy.ravel()], 1))
    return zs[ids == body]


@pytest.mark.parametrize(
    ("shape", "top", "low"), [("frame", 0.0025, None), ("square", 0.0015, None), ("bowl", 0.057, 0.011)]
)
def test_base_heights_are_the_originals(world, shape, top, low):
    """Highest (and, for the bowl, the floor's) ray hit on the base, as measured on the original's bodies; our
    collision margin adds about a millimetre."""
    world.reset()
    spec = get_shape(shape)
    obj = world.spawn(spec, get_texture("red"), np.array(spec.size_low), (0.5, 0.0), 0.0, fixed=True)
    zs = _top_heights(world, obj.body_id)
    assert zs.max() == pytest.approx(top, abs=0.0015), shape
    if low is not None:
        assert zs.min() == pytest.approx(low, abs=0.002), shape


def test_sweep_prompt_images_are_the_originals_size():
    """T12's prompt images of the bounds and the constraint have the original's object pixels within 10 % (top
    view 1960 and 935, front view 1409 and 595); the bounds' walls are 0.04 m wide, not 0.012 m (603 pixels).
    In the top view the line is drawn over the rectangle where they cross (850 and 1780 pixels there)."""
    env = MidasEnv("sweep_without_exceeding", "L1")
    try:
        obs, _ = env.reset(seed=EVAL_SEED_BASE)
        assets = env.prompt_assets
        seg = obs["segm"]["top"]
        assert int((seg == env.task.line.body_id).sum()) == pytest.approx(850, rel=0.1)
        assert int((seg == env.task.bounds.body_id).sum()) == pytest.approx(1780, rel=0.1)
    finally:
        env.close()
    for name, want in (("bounds", {"top": 1960, "front": 1409}), ("constraint", {"top": 935, "front": 595})):
        for view, pixels in want.items():
            got = int((assets[name]["segm"][view] == 0).sum())
            assert got == pytest.approx(pixels, rel=0.1), (name, view, got)


# -- speed-ups that must not change what is seen (issue 21) ------------------------------------------------------
def test_studio_object_images_equal_a_fresh_worlds():
    """The studio clears its objects without a reset (keeping textures) and has no collision shapes; its object
    images must be exactly those of a freshly reset, physical world."""
    from midas.bench.tasks.base import _OBJECT_ASSET_CACHE, ObjectDraw, Scene

    studio, fresh = World(physics=False), World()
    try:
        draws = [
            ObjectDraw(get_shape(s), get_texture(t), np.array(get_shape(s).size_low))
            for s, t in (("letter G", "tiger"), ("bowl", "red and blue stripe"), ("letter G", "tiger"))
        ]
        for d in draws:
            _OBJECT_ASSET_CACHE.clear()
            got = Scene(studio, studio, np.random.default_rng(0)).object_asset(d)
            _OBJECT_ASSET_CACHE.clear()
            want = Scene(fresh, fresh, np.random.default_rng(0)).object_asset(d)
            fresh.reset()
            for view in ("front", "top"):
                assert np.array_equal(got["rgb"][view], want["rgb"][view]), (d.shape.name, view)
                assert np.array_equal(got["segm"][view], want["segm"][view]), (d.shape.name, view)
        assert len(studio._textures) == 2  # loaded once each, kept between images
    finally:
        studio.close()
        fresh.close()


def test_line_check_skips_only_blocks_that_cannot_touch():
    """T12's line check skips blocks farther from the line than their half-diagonal; on random poses near the
    line it must agree with checking every block's points."""
    from midas.bench.tasks.sweep import block_points, inside

    env = MidasEnv("sweep_without_exceeding", "L1")
    try:
        env.reset(seed=EVAL_SEED_BASE)
        task, world = env.task, env.world
        x0, x1, y0, y1 = task.line_box
        rng = np.random.default_rng(0)
        hits = 0
        for _ in range(300):
            for b in task.blocks:
                xy = (rng.uniform(x0 - 0.05, x1 + 0.05), rng.uniform(y0 - 0.05, y1 + 0.05))
                world.set_pose(b.body_id, (*xy, 0.015), rng.uniform(0, 2 * np.pi))
            full = any(inside(block_points(world, b), task.line_box).any() for b in task.blocks)
            assert task._touches_line(env.scene) == full
            hits += full
        assert 0 < hits < 300
    finally:
        env.close()


# -- object sizes (issue 19) -------------------------------------------------------------------------------------
# Median top-view pixels of each object on the original (VIMABench 97e0af1) at reset, over T1, T2, T3, T7, T11,
# T15, T17 (L1) and T8, T14 (L4), 12 seeds each: `benchmarks/fidelity.py`'s per-object table.
ORIGINAL_TOP_PIXELS = {
    "letter A": 267, "letter E": 269, "letter G": 324, "letter M": 414, "letter R": 308, "letter V": 244,
    "block": 306, "shorter block": 308, "cross": 434, "diamond": 364, "triangle": 290, "flower": 472, "heart": 437,
    "hexagon": 476, "pentagon": 439, "star": 302, "L-shaped block": 294, "ring": 374, "round": 456,
    "bowl": 1982, "frame": 386, "container": 1602, "square": 1900, "pallet": 1602, "pan": 1571,
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(ORIGINAL_TOP_PIXELS))
def test_objects_cover_the_originals_top_view_pixels(world, name):
    """Alone at the plate's centre, every object covers the original's median top-view area within 10 %: its
    drawn box is the original's (`ShapeSpec.visible`), and the outlines' proportions (a cross's arms, a ring's
    hole) were set to its areas. Letter T is left out: our font's T has thinner strokes (0.83 of its area)."""
    world.reset()
    spec = get_shape(name)
    size = (np.asarray(spec.size_low) + np.asarray(spec.size_high)) / 2
    obj = world.spawn(spec, get_texture("red"), size, (0.5, 0.0), 0.3, fixed=True)
    _, seg = world.render("top")
    assert int((seg == obj.body_id).sum()) == pytest.approx(ORIGINAL_TOP_PIXELS[name], rel=0.1)


def test_objects_are_drawn_at_the_original_box_and_sampled_with_the_nominal_one(world):
    """A letter E is drawn 0.0575 x 0.102 m, as the original's mesh, while its nominal size (the pose sampler's,
    `obj_size` in the meta info) stays §4's 0.144 m; a scaled nominal size scales what is drawn alike."""
    world.reset()
    spec = get_shape("letter E")
    obj = world.spawn(spec, get_texture("red"), np.array(spec.size_low), (0.5, 0.0), 0.0)
    lo, hi = world.aabb(obj.body_id)
    assert hi[0] - lo[0] == pytest.approx(0.0575 + 0.004, abs=0.002)  # pybullet adds its 2 mm margin
    assert hi[1] - lo[1] == pytest.approx(0.1021 + 0.004, abs=0.002)
    assert obj.info()["obj_size"] == pytest.approx([0.144, 0.144, 0.036])
    assert spec.drawn_size(np.array(spec.size_low) / 2) == pytest.approx([0.0575 / 2, 0.1021 / 2, 0.0327 / 2])
    assert get_shape("block").drawn_size(np.array([0.07, 0.07, 0.07])) == pytest.approx([0.07, 0.07, 0.07])
