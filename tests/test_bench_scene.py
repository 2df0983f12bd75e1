"""Scene facts measured on the original VIMA-Bench (VIMABench 97e0af1, issue 21): the ground band around the
plate, brightness, base heights and the sweep prompt images. Each number here was read off the original."""

import numpy as np
import pytest

from midas.bench.assets import get_shape, get_texture
from midas.bench.env import MidasEnv
from midas.bench.runner import EVAL_SEED_BASE
from midas.bench.world import World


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
