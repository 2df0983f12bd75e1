"""The tabletop world: a pybullet simulation with a ground plane, the dark workspace plate and task objects.

There is no arm. VIMA-Bench drives a UR5 with inverse kinematics millimetre by millimetre, which is most of its
cost and the source of its wall-clock timeouts (spec/vima-bench.md §10). Here the tools are floating and
invisible (`midas.bench.primitives`); everything that touches objects is still real rigid-body physics."""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from midas.bench import camera as cam
from midas.bench.assets import ShapeSpec, TextureSpec, build_geometry, texture_file
from midas.bench.constants import (
    GRAVITY,
    NEUTRAL_GREY,
    PLANE_ID,
    SETTLE_MAX_STEPS,
    SETTLE_SPEED,
    SIM_HZ,
)

PLANE_RGBA = (1.0, 1.0, 1.0, 1.0)  # renders at 239 under camera.py's lighting, as the original's ground
WORKSPACE_RGBA = (0.2, 0.2, 0.2, 1.0)
DRAGGED_MASS = 0.1


@dataclass
class WorldObject:
    """A spawned task object and what the benchmark knows about it (becomes `meta_info["obj_id_to_info"]`)."""

    body_id: int
    shape: ShapeSpec
    texture: TextureSpec
    size: np.ndarray  # nominal: poses are sampled with it; the mesh is drawn at shape.drawn_size(size)
    fixed: bool
    role: str  # free-form label used by tasks, e.g. "dragged", "base", "distractor"
    extra: dict = field(default_factory=dict)
    # Where the original's first observation shows the object's bottom (m), when that is neither where it rests
    # nor its shape's `spawn_lift` above the table (T17's object over a bowl, a twin scene's objects): the env
    # draws its first observation with the object there (`MidasEnv._first_view_lifts`).
    shown_bottom: float | None = None

    def info(self) -> dict:
        return {
            "obj_name": self.shape.name,
            "obj_size": [float(v) for v in self.size],
            "obj_symmetry": self.shape.symmetry,
            "obj_profile": self.shape.profile,
            "obj_alias": list(self.shape.alias),
            "obj_novel_name": list(self.shape.novel_name),
            "texture_name": self.texture.name,
            "texture_color_value": [float(v) for v in self.texture.rgb],
            "fixed": self.fixed,
        }


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2)))


def quat_yaw(q) -> float:
    x, y, z, w = (float(v) for v in q)
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


@functools.cache
def _background(view: str) -> tuple[np.ndarray, np.ndarray]:
    """The empty table seen from `view`: light ground (id 0) around the dark workspace plate (id 1). The
    cameras see 0.51 x 1.02 m, so a band of ground a few pixels wide frames the 0.5 x 1 m plate, as in VIMA."""
    client = p.connect(p.DIRECT)
    try:
        ground = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[0.6, 0.6, 0.0005], rgbaColor=PLANE_RGBA, physicsClientId=client
        )
        p.createMultiBody(0, -1, ground, [0.5, 0, -0.001], physicsClientId=client)
        plate = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[0.25, 0.5, 0.0005], rgbaColor=WORKSPACE_RGBA, physicsClientId=client
        )
        p.createMultiBody(0, -1, plate, [0.5, 0, 0.0], physicsClientId=client)
        rgb, seg = cam.render(client, cam.CAMERAS[view])
    finally:
        p.disconnect(client)
    rgb.setflags(write=False)
    seg = np.where(seg < 0, PLANE_ID, seg).astype(np.int32)
    seg.setflags(write=False)
    return rgb, seg


class World:
    """One pybullet client: the environment's world, or the studio in which prompt images are rendered.

    A studio (`physics=False`) only renders: its bodies get no collision shapes, and `clear_objects` empties it
    between object images without `reset`, which would also drop every loaded texture (measured: loading one
    costs ~3 ms, resetting the simulation ~2 ms, a sizeable share of rendering a prompt image)."""

    STUDIO_RESET_EVERY = 256  # object images between full resets of a studio, so its shape count stays bounded

    def __init__(self, physics: bool = True) -> None:
        self.client = p.connect(p.DIRECT)
        self.physics = physics
        self._cleared = 0
        self.objects: dict[int, WorldObject] = {}
        self._textures: dict[str, int] = {}
        self.sim_steps = 0
        # Called after every simulated step. It must only read the world (render it), never change it: the rollout
        # recorder uses it to draw frames in the middle of an action without the primitives knowing about video.
        self.frame_hook: Callable[[], None] | None = None
        self.reset()

    # -- scene -----------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Empty the world. Body ids restart, so plane = 0 and workspace = 1 (VIMA's segmentation ids)."""
        p.resetSimulation(physicsClientId=self.client)
        p.setTimeStep(1.0 / SIM_HZ, physicsClientId=self.client)
        p.setGravity(0, 0, GRAVITY, physicsClientId=self.client)
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=self.client)
        self.objects = {}
        self._textures = {}
        self.sim_steps = 0
        self._cleared = 0
        # Plane and plate are invisible bodies (ids 0 and 1); their pixels are composited from a once-per-process
        # render of the empty table (`_background`). TinyRenderer shades every covered pixel, so drawing the plate
        # under every scene cost a whole extra image fill, ~5 of ~7 ms per render (measured); the plate is flat,
        # unshadowed and uniformly lit, so compositing gives the same image.
        plane_col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=self.client)
        # A body without a visual shape is drawn from its collision shape (an infinite plane here); a
        # transparent speck keeps the renderer from doing that.
        hidden = p.createVisualShape(p.GEOM_SPHERE, radius=1e-4, rgbaColor=[0, 0, 0, 0], physicsClientId=self.client)
        plane = p.createMultiBody(0, plane_col, hidden, [0, 0, -0.001], physicsClientId=self.client)
        ws = p.createMultiBody(0, -1, -1, [0.5, 0, 0.0], physicsClientId=self.client)
        assert (plane, ws) == (0, 1), "plane and workspace must get ids 0 and 1"

    def clear_objects(self) -> None:
        """Remove the task objects but keep the plane, the plate and the loaded textures (a studio between
        object images, whose ids do not matter); a full `reset` every `STUDIO_RESET_EVERY` calls frees the
        shapes pybullet keeps after `removeBody`."""
        self._cleared += 1
        if self._cleared >= self.STUDIO_RESET_EVERY:
            self.reset()
            return
        for body in sorted(self.objects, reverse=True):
            p.removeBody(body, physicsClientId=self.client)
        self.objects = {}

    def close(self) -> None:
        if self.client >= 0:
            p.disconnect(self.client)
            self.client = -1

    def _texture_id(self, texture: TextureSpec) -> int | None:
        path = texture_file(texture.name)
        if path is None:
            return None
        if path not in self._textures:
            self._textures[path] = p.loadTexture(path, physicsClientId=self.client)
        return self._textures[path]

    def spawn(
        self,
        shape: ShapeSpec,
        texture: TextureSpec,
        size: np.ndarray,
        xy: tuple[float, float],
        yaw: float = 0.0,
        *,
        fixed: bool = False,
        role: str = "",
        z: float | None = None,
        grey: bool = False,
        scale: float = 1.0,
    ) -> WorldObject:
        """Create an object resting on the table (or at height `z` for its centre). `grey` draws it in VIMA's
        neutral grey (novel-concept prompt images); `scale` enlarges it uniformly (the 7x swept-block image)."""
        size = np.asarray(size, dtype=np.float64) * scale
        geom = build_geometry(shape.name, shape.drawn_size(size))
        col = (
            p.createCollisionShape(p.GEOM_MESH, fileName=geom.collision_path, physicsClientId=self.client)
            if shape.solid and self.physics
            else -1
        )
        vis = p.createVisualShape(p.GEOM_MESH, fileName=geom.visual_path, physicsClientId=self.client)
        if z is None:
            z = geom.half_extents[2] + 1e-4
        mass = 0.0 if fixed else DRAGGED_MASS
        body = p.createMultiBody(mass, col, vis, [xy[0], xy[1], z], yaw_quat(yaw), physicsClientId=self.client)
        if grey:
            p.changeVisualShape(body, -1, rgbaColor=(*NEUTRAL_GREY, 1.0), physicsClientId=self.client)
        else:
            tex = self._texture_id(texture)
            if tex is None:
                p.changeVisualShape(body, -1, rgbaColor=(*texture.rgb, 1.0), physicsClientId=self.client)
            else:
                p.changeVisualShape(body, -1, rgbaColor=(1, 1, 1, 1), textureUniqueId=tex, physicsClientId=self.client)
        p.changeDynamics(
            body, -1, lateralFriction=0.6, spinningFriction=0.001, rollingFriction=0.0001,
            restitution=0.0, physicsClientId=self.client,
        )  # fmt: skip
        obj = WorldObject(body, shape, texture, size, fixed, role)
        self.objects[body] = obj
        return obj

    # -- state -----------------------------------------------------------------------------------------------
    def pose(self, body: int) -> tuple[np.ndarray, float]:
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return np.asarray(pos), quat_yaw(orn)

    def xy(self, body: int) -> np.ndarray:
        return self.pose(body)[0][:2]

    def quat(self, body: int) -> np.ndarray:
        return np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=self.client)[1])

    def aabb(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = p.getAABB(body, physicsClientId=self.client)
        return np.asarray(lo), np.asarray(hi)

    def set_pose(self, body: int, xyz, yaw: float) -> None:
        p.resetBasePositionAndOrientation(body, list(xyz), yaw_quat(yaw), physicsClientId=self.client)

    @contextlib.contextmanager
    def raised(self, lifts: dict[int, float]) -> Iterator[None]:
        """Bodies moved up by `lifts` (m) while the block runs, then put back as they were, pose and velocity: a
        picture of another state without simulating it."""
        saved = {
            b: (p.getBasePositionAndOrientation(b, physicsClientId=self.client),
                p.getBaseVelocity(b, physicsClientId=self.client))
            for b in lifts
        }  # fmt: skip
        try:
            for b, dz in lifts.items():
                (x, y, z), orn = saved[b][0]
                p.resetBasePositionAndOrientation(b, [x, y, z + dz], orn, physicsClientId=self.client)
            yield
        finally:
            for b, ((pos, orn), (lin, ang)) in saved.items():
                p.resetBasePositionAndOrientation(b, pos, orn, physicsClientId=self.client)
                p.resetBaseVelocity(b, lin, ang, physicsClientId=self.client)

    # -- physics ---------------------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        for _ in range(n):
            p.stepSimulation(physicsClientId=self.client)
            self.sim_steps += 1
            if self.frame_hook is not None:
                self.frame_hook()

    def is_static(self) -> bool:
        for body, obj in self.objects.items():
            if obj.fixed:
                continue
            lin, _ = p.getBaseVelocity(body, physicsClientId=self.client)
            if np.linalg.norm(lin) > SETTLE_SPEED:
                return False
        return True

    def settle(self, max_steps: int = SETTLE_MAX_STEPS, check_every: int = 4) -> int:
        """Step until every object is slower than 5e-3 m/s, capped by a *simulated*-step budget."""
        done = 0
        while done < max_steps:
            self.step(check_every)
            done += check_every
            if self.is_static():
                break
        return done

    def ray_down(self, x: float, y: float) -> tuple[int, float]:
        """First body hit by a vertical ray at (x, y), and the hit height. -1 when nothing (not even the plane)."""
        hit = p.rayTest([x, y, 1.0], [x, y, -0.05], physicsClientId=self.client)[0]
        return int(hit[0]), float(hit[3][2])

    def rays_down(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Batched `ray_down` over (N, 2) points."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        ids = np.full(len(xy), -1, dtype=np.int64)
        zs = np.zeros(len(xy))
        for start in range(0, len(xy), 8192):
            chunk = xy[start : start + 8192]
            # Rows built by numpy and handed over as Python floats: the same doubles as a per-point list, without
            # a Python loop over numpy scalars (that loop cost as much as the rays; pick_point casts ~600 a call).
            src = np.column_stack([chunk, np.full(len(chunk), 1.0)]).tolist()
            dst = np.column_stack([chunk, np.full(len(chunk), -0.05)]).tolist()
            hits = p.rayTestBatch(src, dst, physicsClientId=self.client)
            ids[start : start + len(hits)] = [hit[0] for hit in hits]
            zs[start : start + len(hits)] = [hit[3][2] for hit in hits]
        return ids, zs

    def contacts(self, body: int) -> list[int]:
        """Bodies touching `body` (the plane included)."""
        return sorted({c[2] for c in p.getContactPoints(bodyA=body, physicsClientId=self.client)})

    # -- rendering -------------------------------------------------------------------------------------------
    def render(self, view: str) -> tuple[np.ndarray, np.ndarray]:
        """RGB (3,128,256) uint8 and segmentation (128,256) uint8 with VIMA's ids: plane 0, workspace 1, objects."""
        rgb, seg = cam.render(self.client, cam.CAMERAS[view])
        bg_rgb, bg_seg = _background(view)
        empty = seg < 0
        rgb = np.where(empty[None], bg_rgb, rgb)
        return np.ascontiguousarray(rgb), np.where(empty, bg_seg, seg).astype(np.uint8)

    def render_object_view(self, view: str) -> tuple[np.ndarray, np.ndarray]:
        """Studio rendering for object prompt assets: white background, object = 0, background = 255."""
        rgb, seg = cam.render(self.client, cam.CAMERAS[view])
        empty = seg < 2
        rgb = np.where(empty[None], np.uint8(255), rgb)  # a new array; a masked assignment took 4x as long
        return rgb, np.where(empty, 255, 0).astype(np.uint8)
