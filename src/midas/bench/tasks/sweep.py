"""T12 sweep_without_exceeding and the sweep machinery T13 reuses (spec/vima-bench.md §2).

"Sweep <DET> {swept_obj} into {bounds} without exceeding {constraint}." A three-sided rectangle opens toward +x,
where two piles of 3 cm blocks wait; the spatula must push exactly the requested number of target blocks into
the strip between the rectangle's open edge and a line, never letting a block touch the line.

As in VIMA-Bench the rectangle is a marking with 0.04 m walls and no collision. The line keeps a 1 mm collision
curb, a deliberate difference: our pushes are fast and a block slides on ~2 cm after the paddle stops, and
without the curb 28 of 75 oracle episodes let a block slide onto the line (measured, issue 21)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from midas.bench.assets import get_shape
from midas.bench.assets import textures as X
from midas.bench.assets.meshes import RECTANGLE_BAR
from midas.bench.tasks.base import Action, ObjectDraw, Scene, Task, in_workspace, make_action
from midas.bench.tasks.rules import Latch
from midas.bench.world import WorldObject

DETERMINERS = {"any": 1, "one": 1, "two": 2, "three": 3, "all": None}
PILE_CORNERS = ((0.57, -0.22), (0.58, 0.03))
BLOCK_GRID = 0.02  # each block is represented by points on a 2 cm grid
LINE_CHECK_EVERY = 50  # simulated steps between line-touch checks during a push (VIMA: every 50)
LANE_GAP = 0.075  # m between oracle lanes: the 10 cm paddle pushing one block clears a 3 cm block in the next lane


def block_points(world, obj: WorldObject) -> np.ndarray:
    """Points on a 2 cm grid over a block's footprint, in world xy (rotation included)."""
    pos, yaw = world.pose(obj.body_id)
    half = obj.size[0] / 2
    ticks = np.arange(-half, half + 1e-9, BLOCK_GRID) if half > BLOCK_GRID else np.array([-half, half])
    gx, gy = np.meshgrid(ticks, ticks)
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.stack([gx.ravel(), gy.ravel()], 1)
    return pos[:2] + local @ np.array([[c, s], [-s, c]])


def path_clear(start: np.ndarray, end: np.ndarray, points: Sequence[np.ndarray]) -> bool:
    """Whether a push from `start` to `end` passes no point (a block's centre) within 6 cm of its line."""
    d = end - start
    length = float(np.linalg.norm(d)) or 1.0
    u = d / length
    for point in points:
        rel = np.asarray(point) - start
        along, across = float(rel @ u), float(abs(rel[0] * u[1] - rel[1] * u[0]))
        if -0.03 < along < length + 0.03 and across < 0.06:
            return False
    return True


def inside(points: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
    x0, x1, y0, y1 = box
    return (points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1)


class SweepTask(Task):
    """Sweep family: scene layout, zone/line geometry, the failure rules and a pushing oracle."""

    end_effector = "spatula"
    verb = "exceeding"
    rect_scale: tuple[float, float] = (1.35, 1.35)
    rect_x = 0.41
    default_sets = {
        "swept_textures": X.DEFAULT_DRAGGED,
        "distractor_textures": X.DEFAULT_DRAGGED,
        "bounds_textures": X.DEFAULT_BASE,
        "constraint_textures": X.DEFAULT_BASE,
    }

    # geometry hooks ------------------------------------------------------------------------------------------
    def place_constraint(self, scene: Scene) -> None:
        """The line at a random depth (25-60 %) inside the rectangle; the zone is the strip outside it."""
        open_x = self.rect_x + self.rect_half[0]
        depth = float(scene.rng.uniform(0.25, 0.6)) * 2 * self.rect_half[0]
        self.line_x = open_x - depth
        self.line_len = 1.35 * 0.25
        self.zone = (self.line_x + self.line_width / 2, open_x, -self.rect_half[1], self.rect_half[1])
        self.line_box = (
            self.line_x - self.line_width / 2,
            self.line_x + self.line_width / 2,
            -self.line_len / 2,
            self.line_len / 2,
        )

    def reset(self, scene: Scene) -> None:
        block = get_shape("small block")
        rect, line = get_shape("three-sided rectangle"), get_shape("line")
        rect_size = np.array(rect.size_low) * np.array([*self.rect_scale, 1.0])
        # The rectangle's mesh opens toward its body +y; at yaw -90° the opening faces world +x (the piles), and
        # its body x/y extents become world y/x. `rect_half` is the nominal outline the zone is measured on; as
        # in VIMA-Bench the walls are centred on it with the open side flush, so the body is a bar wider and half
        # a bar deeper, its centre a quarter bar toward the closed end.
        self.rect_half = (rect_size[1] / 2, rect_size[0] / 2)
        body_size = rect_size + np.array([RECTANGLE_BAR, RECTANGLE_BAR / 2, 0.0])
        self.line_width = float(line.size_low[1])
        self.place_constraint(scene)
        bounds_tex = scene.choice(self.textures("bounds_textures"))
        constraint_tex = scene.choice(self.textures("constraint_textures"), exclude=[bounds_tex])
        self.bounds = scene.world.spawn(
            rect, bounds_tex, body_size, (self.rect_x - RECTANGLE_BAR / 4, 0.0), -np.pi / 2, fixed=True, role="bounds"
        )
        line_size = np.array([self.line_len, self.line_width, line.size_low[2]])
        self.line = scene.world.spawn(
            line, constraint_tex, line_size, (self.line_x, 0.0), np.pi / 2, fixed=True, role="constraint"
        )
        scene.occupied.append((self.rect_x, 0.0, float(np.hypot(*self.rect_half))))
        n = int(scene.rng.choice([1, 2, 3], p=[0.5, 0.25, 0.25]))
        swept_tex = scene.choice(self.textures("swept_textures"))
        distractor_tex = scene.choice(self.textures("distractor_textures"), exclude=[swept_tex])
        size = np.array(block.size_low)
        corners = list(PILE_CORNERS)
        if scene.rng.random() < 0.5:
            corners.reverse()
        self.blocks = self._pile(scene, block, swept_tex, size, n, corners[0], 0.18, "target")
        self.distractor_blocks = self._pile(
            scene, block, distractor_tex, size, n, corners[1], self.distractor_extent, "distractor"
        )
        choices = [d for d, k in DETERMINERS.items() if k is None or k <= n]
        self.det = str(scene.choice(choices))
        self.target_count = n if DETERMINERS[self.det] is None else int(DETERMINERS[self.det])
        self.touched_line = False
        self.swept = Latch(len(self.blocks))
        self._planned = None
        self.prompt = f"Sweep {self.det} {{swept_obj}} into {{bounds}} without {self.verb} {{constraint}}."
        self.prompt_assets = {
            "swept_obj": scene.object_asset(ObjectDraw(block, swept_tex, size, scale=7.0)),
            "bounds": scene.object_asset(ObjectDraw(rect, bounds_tex, body_size)),
            "constraint": scene.object_asset(ObjectDraw(line, constraint_tex, line_size)),
        }

    distractor_extent = 0.09

    def _pile(
        self, scene: Scene, shape, tex, size, n: int, corner: Sequence[float], extent: float, role: str
    ) -> list[WorldObject]:
        region = ((corner[0], min(corner[0] + extent, 0.74)), (corner[1], corner[1] + extent))
        out = []
        for _ in range(n):
            xy = scene.sample_xy(size * 1.2, region=region)
            out.append(scene.world.spawn(shape, tex, size, xy, scene.yaw(), fixed=False, role=role))
        return out

    # rules ---------------------------------------------------------------------------------------------------
    def _in_zone(self, scene: Scene, obj: WorldObject) -> bool:
        return bool(inside(block_points(scene.world, obj), self.zone).all())

    def _touches_line(self, scene: Scene) -> bool:
        """Whether any target block's grid point lies on the line. Runs every 10 simulated steps of a push, so a
        block whose centre is farther from the line's box than its half-diagonal (beyond which none of its
        points can reach) is skipped before its points are computed: the same answer at a fraction of the cost."""
        x0, x1, y0, y1 = self.line_box
        for b in self.blocks:
            x, y = scene.world.xy(b.body_id)
            reach = float(np.hypot(*b.size[:2])) / 2 + 1e-9
            if x0 - reach <= x <= x1 + reach and y0 - reach <= y <= y1 + reach:
                if inside(block_points(scene.world, b), self.line_box).any():
                    return True
        return False

    def on_sim_step(self, scene: Scene) -> bool:
        if self._touches_line(scene):
            self.touched_line = True
        return self.touched_line

    def check(self, scene: Scene) -> tuple[bool, bool]:
        world = scene.world
        if self.touched_line or self._touches_line(scene):
            self.touched_line = True
            return False, True
        if any(inside(block_points(world, d), self.zone).any() for d in self.distractor_blocks):
            return False, True
        # The original's count: a target block wholly in the zone at the end of a step counts for good.
        self.swept.update(self._in_zone(scene, b) for b in self.blocks)
        count = sum(self.swept.met)
        if count == self.target_count:
            return True, False
        if count > self.target_count:
            return False, True
        return False, any(not in_workspace(world.xy(b.body_id)) for b in self.swept.pending(self.blocks))

    # oracle --------------------------------------------------------------------------------------------------
    def _plan(self, scene: Scene) -> list[tuple[WorldObject, np.ndarray]]:
        """Which target blocks go where: the `target_count` blocks nearest the zone, each to a lane at mid-depth as
        near its own y as the zone allows, lanes in the blocks' y order and `LANE_GAP` apart, so no push crosses
        another block's lane and pushes stay short and straight (a long diagonal push drags the other pile
        along; spreading lanes evenly across the zone did that on 2 of 75 seeds once the walls became markings)."""
        if self._planned is None:
            world = scene.world
            chosen = sorted(self.blocks, key=lambda b: world.xy(b.body_id)[0])[: self.target_count]
            chosen.sort(key=lambda b: world.xy(b.body_id)[1])
            x0, x1, y0, y1 = self.zone
            half = min(0.09, (y1 - y0) / 2 - 0.035)
            lanes = np.clip([world.xy(b.body_id)[1] for b in chosen], -half, half)
            for i in range(1, len(lanes)):
                lanes[i] = max(lanes[i], lanes[i - 1] + LANE_GAP)
            lanes[-1] = min(lanes[-1], half)
            for i in range(len(lanes) - 2, -1, -1):
                lanes[i] = min(lanes[i], lanes[i + 1] - LANE_GAP)
            x = (x0 + x1) / 2 + 0.003
            self._planned = [(b, np.array([x, y])) for b, y in zip(chosen, lanes)]
        return self._planned

    def _path_clear(self, scene: Scene, start: np.ndarray, end: np.ndarray, mover: WorldObject) -> bool:
        others = [o for o in self.blocks + self.distractor_blocks if o is not mover]
        return path_clear(start, end, [scene.world.xy(o.body_id) for o in others])

    def push_toward(self, scene: Scene, obj: WorldObject, goal: np.ndarray) -> Action:
        """A push that leaves the block's centre near `goal`: the paddle stops 2 cm (its half-thickness plus the
        block's half-size) short, and the env pulls the end 5 cm in, so the requested end is 3 cm past the goal."""
        xy = scene.world.xy(obj.body_id)
        u = goal - xy
        u = u / (np.linalg.norm(u) or 1.0)
        start = xy - 0.01 * u
        end = goal - 0.02 * u + 0.05 * u
        return make_action(start, (0, 0, 0, 1), end, (0, 0, 0, 1))

    def oracle(self, scene: Scene) -> Action | None:
        world = scene.world
        if sum(self._in_zone(scene, b) for b in self.blocks) >= self.target_count:
            return None
        todo = [(b, slot) for b, slot in self._plan(scene) if not self._in_zone(scene, b)]
        if not todo:
            return None
        # Prefer a push that is clear now and leaves every later push clear once this block sits in its lane.
        clear_now = [(b, slot) for b, slot in todo if self._path_clear(scene, world.xy(b.body_id), slot, b)]
        for b, slot in clear_now:
            later = [(o, s) for o, s in todo if o is not b]
            if all(path_clear(world.xy(o.body_id), s, [slot]) for o, s in later):
                return self.push_toward(scene, b, slot)
        return self.push_toward(scene, *(clear_now or todo)[0])


class SweepWithoutExceeding(SweepTask):
    name = "sweep_without_exceeding"
    aliases = ("sweep",)
    oracle_max_steps = 8
