"""Action primitives with floating, invisible tools: suction pick-and-place and spatula push.

VIMA-Bench moves a UR5 through IK at 0.01 rad per step under a 5 s wall-clock timeout (spec/vima-bench.md §6,
§10). The outcome a policy cares about is the same here — what gets picked, where and how it lands, what a push
sweeps — but the tool is a constraint (suction) or a kinematically driven paddle (spatula), so an action costs a
few hundred simulated steps and never depends on wall-clock time."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from midas.bench.constants import PLANE_ID, WORKSPACE_ID
from midas.bench.world import World, yaw_quat

TRAVEL_STEP = 0.02  # m of tool travel per simulated step while carrying (the tool is a ghost: no arm dynamics)
LOWER_STEP = 0.002  # m per simulated step on the final approach, so contact is detected within 2 mm
APPROACH = 0.04  # start the slow descent this far above the estimated landing height
CARRY_CLEARANCE = 0.05  # carry the object this far above the tallest thing in the scene
MAX_FORCE = 500.0
# The original's suction holds an object when its tip comes down a little outside the object's top-view edge
# (its tip is a 1 mm cylinder whose contacts are checked with pybullet's margins; twin episodes measured ~2 mm,
# docs/benchmark.md "Pick reach"). The tool here meets the highest thing within this radius of the pick point.
PICK_REACH = 0.002
_ANGLES = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)  # 16 rays on the circle meet any edge inside 0.98 reach
_REACH_OFFSETS = np.concatenate([np.zeros((1, 2)), PICK_REACH * np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], 1)])

SPATULA_HALF = (0.005, 0.05, 0.02)  # paddle: 1 cm thick, 10 cm wide, 4 cm tall
PUSH_HEIGHT = 0.005 + SPATULA_HALF[2]  # paddle centre height: its lower edge 5 mm above the table
PUSH_STEP = 0.002  # m per simulated step while pushing (0.48 m/s)
PUSH_START_BACK = 0.02  # VIMA moves the push start 2 cm back ...
PUSH_END_IN = 0.05  # ... and pulls the end 5 cm in, along the push direction


@dataclass
class PrimitiveResult:
    touched: int | None  # body picked or None (a pick on nothing is a legal no-op)
    sim_steps: int


def _quat_mul(a, b) -> tuple[float, float, float, float]:
    return tuple(p.multiplyTransforms([0, 0, 0], a, [0, 0, 0], b)[1])  # type: ignore[return-value]


def _conj(q) -> tuple[float, float, float, float]:
    return (-q[0], -q[1], -q[2], q[3])


class _Grip:
    """A stiff fixed constraint that drives a body to world poses: the floating tool.

    pybullet 3.2.7 (measured) holds a world-fixed body at `conj(child0)` after `createConstraint` and at
    `child * conj(child0)` after `changeConstraint`; this class hides that so `move` takes the body's pose."""

    def __init__(self, world: World, body: int) -> None:
        self.world = world
        pos, self.orn0 = p.getBasePositionAndOrientation(body, physicsClientId=world.client)
        self.cid = p.createConstraint(
            body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos, _conj(self.orn0), physicsClientId=world.client
        )

    def move(self, pos, orn) -> None:
        child = _quat_mul(orn, _conj(self.orn0))
        p.changeConstraint(self.cid, list(pos), child, maxForce=MAX_FORCE, physicsClientId=self.world.client)

    def release(self) -> None:
        p.removeConstraint(self.cid, physicsClientId=self.world.client)


def touch_down(world: World, xy: np.ndarray) -> tuple[int, float]:
    """The body the suction tool meets coming down at `xy`, and the height where it meets it: the body a vertical
    ray at `xy` hits when that is an object, else the highest object hit by rays on a circle of radius PICK_REACH
    around it. A single ray missed objects the original picks: its oracle picks ring and block edges (issue 34).
    The centre's object keeps its priority, so a pick on an object is the same as before the reach."""
    ids, zs = world.rays_down(_REACH_OFFSETS + np.asarray(xy, dtype=np.float64)[:2])
    movable = np.array([i in world.objects and not world.objects[i].fixed for i in ids.tolist()])
    k = 0 if movable[0] or not movable.any() else int(np.argmax(np.where(movable, zs, -np.inf)))
    return int(ids[k]), float(zs[k])


def _scene_top(world: World, exclude: int) -> float:
    tops = [world.aabb(b)[1][2] for b in world.objects if b != exclude]
    return max(tops, default=0.0)


def pick_place(
    world: World,
    pose0_xy: np.ndarray,
    pose0_quat: np.ndarray,
    pose1_xy: np.ndarray,
    pose1_quat: np.ndarray,
    step_hook=None,
) -> PrimitiveResult:
    """Suction: touch down at pose0, attach to the touched body, lift, carry to pose1 while turning the tool from
    pose0's to pose1's orientation, lower until contact, release, let the scene settle.

    The object keeps its offset from the suction point, so it rotates about that point (as a real suction cup
    does) and lands where the tool goes; oracles account for this when they choose pose1.

    Longer than 60 lines on purpose (the one exception in src/): it is one physical sequence whose phases share
    the grasp transform and the step count, and reads best as the motion it performs, top to bottom."""
    start_steps = world.sim_steps
    body, hit_z = touch_down(world, pose0_xy)
    obj = world.objects.get(body)
    if obj is None or obj.fixed or body in (PLANE_ID, WORKSPACE_ID):
        world.settle()
        return PrimitiveResult(None, world.sim_steps - start_steps)

    tool_pos = np.array([pose0_xy[0], pose0_xy[1], hit_z])
    tool_orn = tuple(float(v) for v in pose0_quat)
    obj_pos, obj_orn = p.getBasePositionAndOrientation(body, physicsClientId=world.client)
    inv_pos, inv_orn = p.invertTransform(tool_pos.tolist(), tool_orn)
    rel_pos, rel_orn = p.multiplyTransforms(inv_pos, inv_orn, obj_pos, obj_orn)
    grip = _Grip(world, body)

    def hold(pos: np.ndarray, orn) -> None:
        o_pos, o_orn = p.multiplyTransforms(pos.tolist(), orn, rel_pos, rel_orn)
        grip.move(o_pos, o_orn)
        world.step()
        if step_hook is not None:
            step_hook()

    def travel(src: np.ndarray, dst: np.ndarray, orn_src, orn_dst, step: float) -> None:
        n = max(1, int(np.ceil(np.linalg.norm(dst - src) / step)))
        for k in range(1, n + 1):
            f = k / n
            orn = p.getQuaternionSlerp(orn_src, orn_dst, f) if orn_src != orn_dst else orn_src
            hold(src + (dst - src) * f, orn)

    carry_z = _scene_top(world, body) + CARRY_CLEARANCE + (tool_pos[2] - world.aabb(body)[0][2])
    up = np.array([tool_pos[0], tool_pos[1], carry_z])
    travel(tool_pos, up, tool_orn, tool_orn, TRAVEL_STEP)
    place_orn = tuple(float(v) for v in pose1_quat)
    # The object's orientation follows the tool's change from pose0 to pose1 (delta = q1 * q0^-1).
    delta = _quat_mul(place_orn, p.invertTransform([0, 0, 0], tool_orn)[1])
    tool_orn_end = _quat_mul(delta, tool_orn)
    above = np.array([pose1_xy[0], pose1_xy[1], carry_z])
    travel(up, above, tool_orn, tool_orn_end, TRAVEL_STEP)

    # Estimate the landing height from rays under the held object's footprint, then descend slowly.
    lo, hi = world.aabb(body)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 7), np.linspace(lo[1], hi[1], 7))
    ids, zs = world.rays_down(np.stack([gx.ravel(), gy.ravel()], 1))
    support = float(max((z for i, z in zip(ids, zs) if i != body), default=0.0))
    bottom_gap = lo[2] - support
    approach = above.copy()
    approach[2] = above[2] - max(0.0, bottom_gap - APPROACH)
    travel(above, approach, tool_orn_end, tool_orn_end, TRAVEL_STEP)
    pos = approach.copy()
    for _ in range(int(2 * APPROACH / LOWER_STEP) + 50):
        others = [b for b in world.contacts(body) if b != body]
        if others:
            break
        pos[2] -= LOWER_STEP
        hold(pos, tool_orn_end)
    grip.release()
    p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=world.client)
    world.settle()
    return PrimitiveResult(body, world.sim_steps - start_steps)


def push(world: World, pose0_xy: np.ndarray, pose1_xy: np.ndarray, step_hook=None) -> PrimitiveResult:
    """Spatula: a paddle facing the push direction sweeps along the table from pose0 to pose1.

    Requested rotations are ignored, as in VIMA-Bench; the start moves 2 cm back and the end 5 cm in. The paddle
    is a real dynamic body driven by a stiff constraint, so blocks are pushed by contact forces. It exists only
    during the push, so it never appears in an observation."""
    start_steps = world.sim_steps
    p0, p1 = np.asarray(pose0_xy, float), np.asarray(pose1_xy, float)
    vec = p1 - p0
    length = float(np.linalg.norm(vec))
    if length < 1e-6:
        world.settle()
        return PrimitiveResult(None, world.sim_steps - start_steps)
    d = vec / length
    theta = float(np.arctan2(d[1], d[0]))
    start = p0 - PUSH_START_BACK * d
    end = p1 - PUSH_END_IN * d
    if np.dot(end - start, d) <= 0:
        end = start
    orn = yaw_quat(theta)
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=SPATULA_HALF, physicsClientId=world.client)
    pos0 = [start[0], start[1], PUSH_HEIGHT]
    paddle = p.createMultiBody(0.5, col, -1, pos0, orn, physicsClientId=world.client)
    p.changeDynamics(paddle, -1, lateralFriction=0.9, physicsClientId=world.client)  # grip: blocks must not slide off
    grip = _Grip(world, paddle)
    n = max(1, int(np.ceil(np.linalg.norm(end - start) / PUSH_STEP)))
    for k in range(1, n + 1):
        xy = start + (end - start) * (k / n)
        grip.move([xy[0], xy[1], PUSH_HEIGHT], orn)
        world.step()
        if step_hook is not None and k % 10 == 0:
            step_hook()
    grip.release()
    p.removeBody(paddle, physicsClientId=world.client)
    world.settle()
    if step_hook is not None:
        step_hook()
    return PrimitiveResult(None, world.sim_steps - start_steps)
