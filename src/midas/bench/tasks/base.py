"""What every task shares: the scene context, pose sampling, prompt-asset rendering and oracle geometry.

A task is one class with `reset` (sample a scene, build the prompt and its assets), `oracle` (the next expert
action, or None) and `check` (success, failure), in the style of Ravens and VIMA-Bench. Partitions change a task
only through constructor arguments (shape and texture sets), exactly as VIMA-Bench's partition YAMLs do."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from midas.bench.assets import ShapeSpec, TextureSpec, get_shape, get_texture
from midas.bench.constants import ROT_EPS, WORKSPACE_HIGH, WORKSPACE_LOW
from midas.bench.world import World, WorldObject, yaw_quat
from midas.contract import ACTION_HIGH, ACTION_LOW

Action = dict[str, np.ndarray]


_OBJECT_ASSET_CACHE: dict[tuple, tuple[dict, dict]] = {}
_OBJECT_ASSET_CACHE_SIZE = 512


class SamplingError(ValueError):
    """A scene could not be sampled (no free space); the env retries with a derived seed, as VIMA-Bench does."""


@dataclass
class ObjectDraw:
    """An object to show in a prompt image without it being in the environment."""

    shape: ShapeSpec
    texture: TextureSpec
    size: np.ndarray
    xy: tuple[float, float] = (0.5, 0.0)
    yaw: float = 0.0
    grey: bool = False
    scale: float = 1.0
    z: float | None = None  # centre height; None rests it on the table (stacked frames need it higher)

    @staticmethod
    def of(obj: WorldObject, world: World, **kw: Any) -> ObjectDraw:
        pos, yaw = world.pose(obj.body_id)
        return ObjectDraw(obj.shape, obj.texture, obj.size, (float(pos[0]), float(pos[1])), yaw, **kw)


@dataclass
class Scene:
    """The context a task works in: the env's world, the studio world for prompt images, and the episode rng."""

    world: World
    studio: World
    rng: np.random.Generator
    occupied: list[tuple[float, float, float]] = field(default_factory=list)

    # -- sampling --------------------------------------------------------------------------------------------
    def sample_xy(
        self,
        size: np.ndarray,
        region: tuple[tuple[float, float], tuple[float, float]] | None = None,
        tries: int = 200,
        reserve: bool = True,
    ) -> tuple[float, float]:
        """A free position for an object of `size`, kept entirely inside the workspace (or `region`).

        Free space is approximated by discs of the objects' half-diagonals: simpler than VIMA's eroded heightmap
        and conservative, so objects never start touching or inside a hollow base."""
        radius = float(np.hypot(size[0], size[1]) / 2)
        (x0, x1), (y0, y1) = (
            region if region else ((WORKSPACE_LOW[0], WORKSPACE_HIGH[0]), (WORKSPACE_LOW[1], WORKSPACE_HIGH[1]))
        )
        margin = min(radius, 0.5 * (x1 - x0) - 1e-3, 0.5 * (y1 - y0) - 1e-3) if region is None else 0.0
        for _ in range(tries):
            x = float(self.rng.uniform(x0 + margin, x1 - margin))
            y = float(self.rng.uniform(y0 + margin, y1 - margin))
            if all(np.hypot(x - ox, y - oy) > radius + orad + 0.005 for ox, oy, orad in self.occupied):
                if reserve:
                    self.occupied.append((x, y, radius))
                return x, y
        raise SamplingError(f"no free space left for an object of size {np.round(size, 3).tolist()}")

    def reserve(self, xy: Sequence[float], size: np.ndarray) -> None:
        self.occupied.append((float(xy[0]), float(xy[1]), float(np.hypot(size[0], size[1]) / 2)))

    def yaw(self) -> float:
        return float(self.rng.uniform(0, 2 * np.pi))

    def choice(self, items: Sequence[Any], exclude: Sequence[Any] = ()) -> Any:
        pool = [i for i in items if i not in exclude]
        if not pool:
            raise SamplingError(f"nothing left to choose from {list(items)} after excluding {list(exclude)}")
        return pool[int(self.rng.integers(len(pool)))]

    def spawn(
        self, shape: ShapeSpec, texture: TextureSpec, *, fixed: bool, role: str, size: np.ndarray | None = None,
        xy: tuple[float, float] | None = None, yaw: float | None = None, region=None,
    ) -> WorldObject:  # fmt: skip
        size = shape.sample_size(self.rng) if size is None else size
        if xy is None:
            xy = self.sample_xy(size, region)
        return self.world.spawn(shape, texture, size, xy, self.yaw() if yaw is None else yaw, fixed=fixed, role=role)

    # -- prompt assets ---------------------------------------------------------------------------------------
    def object_asset(self, draw: ObjectDraw) -> dict:
        """VIMA object placeholder: the object alone at (0.5, 0) with yaw π/2 on white; object 0, background 255.

        The image depends only on (shape, texture, size, grey, scale), so renders are memoised per process:
        identical bytes, a fraction of the cost (most shapes have a fixed size)."""
        key = (draw.shape.name, draw.texture.name, tuple(np.round(draw.size, 6)), draw.grey, draw.scale)
        cached = _OBJECT_ASSET_CACHE.get(key)
        if cached is None:
            self.studio.clear_objects()
            self.studio.spawn(
                draw.shape, draw.texture, draw.size, (0.5, 0.0), np.pi / 2, fixed=True, grey=draw.grey, scale=draw.scale
            )
            rgb, segm = {}, {}
            for view in ("front", "top"):
                rgb[view], segm[view] = self.studio.render_object_view(view)
            cached = (rgb, segm)
            if len(_OBJECT_ASSET_CACHE) >= _OBJECT_ASSET_CACHE_SIZE:
                _OBJECT_ASSET_CACHE.pop(next(iter(_OBJECT_ASSET_CACHE)))
            _OBJECT_ASSET_CACHE[key] = cached
        rgb = {v: a.copy() for v, a in cached[0].items()}
        segm: dict[str, Any] = {v: a.copy() for v, a in cached[1].items()}
        segm["obj_info"] = {"obj_id": 0, "obj_name": draw.shape.name, "obj_color": draw.texture.name}
        return {"rgb": rgb, "segm": segm, "placeholder_type": "object"}

    def scene_asset(self, draws: Sequence[ObjectDraw]) -> dict:
        """VIMA scene placeholder: plane 0, workspace 1, the listed objects from 2; views in (top, front) order.

        An object without a height is drawn where the original's scene renderer puts it, which simulates nothing:
        its kitting shapes `ShapeSpec.spawn_lift` above the table (VIMA-Data's rearrange goal scene shows its
        letters 3-3.5 px higher in the front view than the same letters resting there after the episode;
        SCENE_VERSION 9)."""
        self.studio.reset()
        info = []
        for d in draws:
            z = d.z
            if z is None and d.shape.origin_at_bottom:
                size = np.asarray(d.size, dtype=np.float64) * d.scale
                z = d.shape.placed_centre(size, float(size[2]) / 2)
            o = self.studio.spawn(d.shape, d.texture, d.size, d.xy, d.yaw, fixed=True, grey=d.grey, scale=d.scale, z=z)
            info.append({"obj_id": o.body_id, "obj_name": d.shape.name, "obj_color": d.texture.name})
        rgb, segm = {}, {}
        for view in ("top", "front"):
            rgb[view], segm[view] = self.studio.render(view)
        segm["obj_info"] = info
        return {"rgb": rgb, "segm": segm, "placeholder_type": "scene"}


# -- oracle geometry ------------------------------------------------------------------------------------------
def pick_point(world: World, body: int, spacing: float = 0.004) -> np.ndarray:
    """The point of `body` a suction cup should touch: the top-visible pixel deepest inside its silhouette.

    Object centres can lie on empty space (a ring, the letter V), so like VIMA's oracle we pick on the object's
    own pixels of a top-down height map, as far from its edges as possible."""
    lo, hi = world.aabb(body)
    xs = np.arange(lo[0] + spacing / 2, hi[0], spacing)
    ys = np.arange(lo[1] + spacing / 2, hi[1], spacing)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    ids, _ = world.rays_down(np.stack([gx.ravel(), gy.ravel()], 1))
    mask = (ids == body).reshape(gx.shape)
    if not mask.any():
        return world.xy(body)
    centre = world.xy(body)
    best = cur = mask
    while cur.any():
        best = cur
        nxt = cur.copy()
        nxt[1:] &= cur[:-1]
        nxt[:-1] &= cur[1:]
        nxt[:, 1:] &= cur[:, :-1]
        nxt[:, :-1] &= cur[:, 1:]
        nxt[0], nxt[-1], nxt[:, 0], nxt[:, -1] = False, False, False, False
        cur = nxt
    pts = np.stack([gx[best], gy[best]], 1)
    k = int(np.argmin(np.linalg.norm(pts - centre, axis=1)))
    return pts[k]


def wrap_angle(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def symmetric_delta(delta: float, symmetry: float | None) -> float:
    """The smallest rotation equivalent to `delta` for an object with the given symmetry angle."""
    if not symmetry or symmetry <= 0:
        return 0.0
    d = delta % symmetry
    return float(d - symmetry if d > symmetry / 2 else d)


def rotation_error(yaw: float, target: float, symmetry: float | None) -> float:
    return abs(symmetric_delta(yaw - target, symmetry if symmetry else 2 * np.pi))


def pick_place_action(world: World, body: int, goal_xy: Sequence[float], delta_yaw: float = 0.0) -> Action:
    """An oracle action that lands `body`'s centre on `goal_xy` turned by `delta_yaw`.

    The suction point is off-centre, and the object turns about it, so the place point is the goal minus the
    rotated pick offset."""
    pick = pick_point(world, body)
    offset = world.xy(body) - pick
    c, s = np.cos(delta_yaw), np.sin(delta_yaw)
    place = np.asarray(goal_xy, dtype=np.float64) - np.array(
        [c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]]
    )
    return make_action(pick, (0.0, 0.0, 0.0, 1.0), place, yaw_quat(delta_yaw))


def make_action(p0: Sequence[float], q0: Sequence[float], p1: Sequence[float], q1: Sequence[float]) -> Action:
    """An env action, positions clipped into the action bounds (VIMA clips oracle actions the same way)."""
    return {
        "pose0_position": np.clip(np.asarray(p0, np.float32), ACTION_LOW, ACTION_HIGH),
        "pose0_rotation": np.asarray(q0, np.float32),
        "pose1_position": np.clip(np.asarray(p1, np.float32), ACTION_LOW, ACTION_HIGH),
        "pose1_rotation": np.asarray(q1, np.float32),
    }


def in_workspace(xy: np.ndarray) -> bool:
    return bool(WORKSPACE_LOW[0] <= xy[0] <= WORKSPACE_HIGH[0] and WORKSPACE_LOW[1] <= xy[1] <= WORKSPACE_HIGH[1])


# -- the task interface ---------------------------------------------------------------------------------------
class Task(ABC):
    """One benchmark task. Constructor keyword arguments are what a partition changes (shape/texture sets)."""

    name: ClassVar[str]
    aliases: ClassVar[tuple[str, ...]] = ()
    end_effector: ClassVar[str] = "suction"
    oracle_max_steps: ClassVar[int] = 3
    pos_eps: ClassVar[float] = 0.1
    # Code defaults (what L3/L4 fall back to); partitions override them through the constructor.
    default_sets: ClassVar[dict[str, tuple[str, ...]]] = {}

    def __init__(self, **sets: Sequence[str]) -> None:
        unknown = set(sets) - set(self.default_sets)
        if unknown:
            raise TypeError(f"{self.name} takes {sorted(self.default_sets)}, not {sorted(unknown)}")
        self.sets: dict[str, tuple[str, ...]] = {k: tuple(sets.get(k, v)) for k, v in self.default_sets.items()}
        self.prompt: str = ""
        self.prompt_assets: dict[str, dict] = {}
        self.max_steps = self.oracle_max_steps
        self.scene: Scene | None = None

    def shapes(self, key: str) -> list[ShapeSpec]:
        return [get_shape(n) for n in self.sets[key]]

    def textures(self, key: str) -> list[TextureSpec]:
        return [get_texture(n) for n in self.sets[key]]

    def begin(self, scene: Scene) -> None:
        self.scene = scene
        self.prompt, self.prompt_assets = "", {}
        self.max_steps = self.oracle_max_steps
        self.reset(scene)
        self.start_progress()

    @abstractmethod
    def reset(self, scene: Scene) -> None:
        """Spawn the scene and set `self.prompt` and `self.prompt_assets`."""

    def start_progress(self) -> None:
        """Start what `check` keeps from step to step (goals met for good, tasks/rules.py), once the episode's
        objects and goals are set: `begin` calls it after `reset`, and a twin scene (bench/twin.py) after it sets
        them from a description, so both start an episode's progress the same way. Tasks without such state keep
        this one, which keeps nothing."""
        return None

    @abstractmethod
    def oracle(self, scene: Scene) -> Action | None:
        """The expert's next action, or None when it has nothing left to do."""

    @abstractmethod
    def check(self, scene: Scene) -> tuple[bool, bool]:
        """(success, failure) of the current state; called after every action."""

    def on_sim_step(self, scene: Scene) -> bool:
        """Called during pushes (every few simulated steps). Return True to flag an irrecoverable failure."""
        return False

    @staticmethod
    def within(world: World, a: WorldObject, xy: Sequence[float], eps: float) -> bool:
        return bool(np.linalg.norm(world.xy(a.body_id) - np.asarray(xy)[:2]) <= eps)


__all__ = [
    "Action", "ObjectDraw", "ROT_EPS", "SamplingError", "Scene", "Task", "in_workspace", "make_action",
    "pick_place_action", "pick_point", "rotation_error", "symmetric_delta", "wrap_angle",
]  # fmt: skip
