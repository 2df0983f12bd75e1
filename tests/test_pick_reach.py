"""The suction's reach (issue 34): like the original's, the tool holds an object when it comes down a little
outside the object's top-view edge, and a pick on an object is decided by that object alone."""

import numpy as np
import pybullet as p
import pytest

from midas.bench.assets import get_shape, get_texture
from midas.bench.primitives import PICK_REACH, pick_place, touch_down
from midas.bench.world import World, yaw_quat

IDENTITY = np.array(yaw_quat(0.0))


@pytest.fixture
def world():
    w = World()
    yield w
    w.close()


def _block(world: World, xy=(0.5, 0.0), side=0.07, **kw):
    return world.spawn(get_shape("block"), get_texture("red"), np.array([side, side, side]), xy, 0.0, **kw)


def _edge_x(world: World, body: int) -> float:
    """The object's top-view edge on +x through its centre, found by rays every 0.05 mm (the AABB has a margin)."""
    cx, cy = world.xy(body)
    xs = cx + np.arange(0.0, 0.1, 5e-5)
    ids, _ = world.rays_down(np.stack([xs, np.full_like(xs, cy)], 1))
    return float(xs[np.flatnonzero(ids == body).max()])


def _shift_to_gap(world: World, body: int, edge: float, gap: float) -> None:
    """Move `body` along x so that its -x edge is `gap` beyond `edge` (the block is symmetric about its centre)."""
    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=world.client)
    half = _edge_x(world, body) - pos[0]
    p.resetBasePositionAndOrientation(body, [edge + gap + half, pos[1], pos[2]], orn, physicsClientId=world.client)


@pytest.mark.parametrize("beyond", [0.0005, 0.6 * PICK_REACH, 0.95 * PICK_REACH])
def test_a_pick_just_outside_the_edge_holds_and_carries_the_object(world, beyond):
    obj = _block(world)
    pick = np.array([_edge_x(world, obj.body_id) + beyond, 0.0])
    start = world.xy(obj.body_id).copy()
    result = pick_place(world, pick, IDENTITY, pick + [-0.1, 0.15], IDENTITY)
    assert result.touched == obj.body_id
    assert np.linalg.norm(world.xy(obj.body_id) - start - [-0.1, 0.15]) < 0.01


@pytest.mark.parametrize("beyond", [1.5 * PICK_REACH, 0.01])
def test_a_pick_beyond_the_reach_touches_nothing(world, beyond):
    obj = _block(world)
    pick = np.array([_edge_x(world, obj.body_id) + beyond, 0.0])
    start = world.xy(obj.body_id).copy()
    assert pick_place(world, pick, IDENTITY, pick + [-0.1, 0.15], IDENTITY).touched is None
    assert np.allclose(world.xy(obj.body_id), start, atol=1e-4)


def test_the_object_under_the_tool_wins_over_a_taller_one_in_reach(world):
    low = _block(world, (0.5, 0.0), side=0.04)
    tall = _block(world, (0.7, 0.0), side=0.08)
    _shift_to_gap(world, tall.body_id, _edge_x(world, low.body_id), PICK_REACH / 2)
    body, z = touch_down(world, np.array([_edge_x(world, low.body_id) - 0.0005, 0.0]))
    assert body == low.body_id
    assert z == pytest.approx(world.aabb(low.body_id)[1][2], abs=2e-3)


def test_off_every_object_the_tool_meets_the_highest_in_reach(world):
    low = _block(world, (0.5, 0.0), side=0.04)
    tall = _block(world, (0.7, 0.0), side=0.08)
    _shift_to_gap(world, tall.body_id, _edge_x(world, low.body_id), PICK_REACH)
    gap_middle = _edge_x(world, low.body_id) + PICK_REACH / 2
    assert touch_down(world, np.array([gap_middle, 0.0]))[0] == tall.body_id


def test_a_fixed_object_is_never_picked_even_in_reach(world):
    obj = _block(world, fixed=True)
    pick = np.array([_edge_x(world, obj.body_id) + PICK_REACH / 2, 0.0])
    assert pick_place(world, pick, IDENTITY, pick + [-0.1, 0.1], IDENTITY).touched is None
