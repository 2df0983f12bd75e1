"""T13 sweep_without_touching: "Sweep <DET> {swept_obj} into {bounds} without touching {constraint}."
(spec/vima-bench.md §2).

T12's scene with a narrow, deep rectangle (scale 0.86 x 1.5 at x = 0.39: 0.172 m wide, 0.30 m deep) whose
opening is barred by a 0.75 x 0.25 m line; the whole rectangle is the zone. The line is 0.1875 m long, longer
than the opening is wide, so no block can be pushed straight in: the oracle takes each block out of its pile
sideways into a lane beside the rectangle, along the lane past the line, and then across the side wall (a
marking without collision, as in the original) into the zone - three pushes a block, up to 14 steps. Failure
rules are T12's (a target block touching the line at any time, a distractor in the zone, too many blocks in, a
block leaving the workspace).

The line lies just inside the opening (its outer edge on the rectangle's open edge), so blocks spawned at the
pile corners (x >= 0.57) never start on it."""

from __future__ import annotations

import numpy as np

from midas.bench.tasks.base import Action, Scene
from midas.bench.tasks.sweep import SweepTask
from midas.bench.world import WorldObject

LANES = (0.14, 0.17, 0.2, 0.23, 0.26, 0.29)  # |y| of the lanes beside the rectangle
LINE_CLEAR = 0.125  # a block's |y| must be at least this to pass the line's end (0.094) untouched, turned or not
SLOT_XS = (0.44, 0.36, 0.28)  # where blocks cross into the zone: 8 cm apart, wider than the paddle's reach
NEAR = 0.025  # a block this close to a lane or slot coordinate counts as on it
SLIDE = 0.02  # how far a block slides on after a long push; aimed short by this much


class SweepWithoutTouching(SweepTask):
    name = "sweep_without_touching"
    verb = "touching"
    oracle_max_steps = 14
    rect_scale = (0.86, 1.5)
    rect_x = 0.39
    distractor_extent = 0.18  # T12 squeezes its distractor pile into 0.09 m; T13 does not

    def place_constraint(self, scene: Scene) -> None:
        open_x = self.rect_x + self.rect_half[0]
        self.line_len = 0.75 * 0.25
        self.line_x = open_x - self.line_width / 2
        self.zone = (self.rect_x - self.rect_half[0], open_x, -self.rect_half[1], self.rect_half[1])
        self.line_box = (open_x - self.line_width, open_x, -self.line_len / 2, self.line_len / 2)

    def reset(self, scene: Scene) -> None:
        super().reset(scene)
        self._routes: dict[int, list] = {}  # body id -> [slot x, lane y, pushes so far], fixed once a block starts

    # oracle --------------------------------------------------------------------------------------------------
    def _lane(self, scene: Scene, block: WorldObject, slot_x: float) -> float | None:
        """The y of the nearest lane on the pile's side whose two pushes (sideways out of the pile, then along the
        lane to `slot_x`) sweep no other block; None when every lane is blocked."""
        xy = scene.world.xy(block.body_id)
        side = 1.0 if np.mean([scene.world.xy(b.body_id)[1] for b in self.blocks]) > 0 else -1.0
        for lane in sorted(LANES, key=lambda ly: abs(ly - abs(xy[1]))):
            y = side * lane
            turn = np.array([xy[0], y])
            if self._path_clear(scene, xy, turn, block) and self._path_clear(scene, turn, np.array([slot_x, y]), block):
                return y
        return None

    def _next_push(self, scene: Scene, block: WorldObject) -> Action:
        """The push for where the block is now: sideways out of its pile into the lane, along the lane past the
        line, then across the side wall into the zone. Blocks slide on for up to ~3 cm after the paddle stops, so
        only the first push aims for the planned lane exactly (re-aiming would oscillate); later pushes keep the
        lane the block is in, unless it is too close to the line's end."""
        route = self._routes[block.body_id]
        slot_x, lane_y, phase = route
        route[2] += 1
        x, y = scene.world.xy(block.body_id)
        if x > slot_x + NEAR:
            if abs(y) < LINE_CLEAR or (phase == 0 and abs(y - lane_y) > NEAR):
                return self.push_toward(scene, block, np.array([x, lane_y]))  # sideways out of the pile
            return self.push_toward(scene, block, np.array([slot_x + SLIDE, y]))  # along the lane, past the line
        return self.push_toward(scene, block, np.array([x, np.sign(lane_y) * SLIDE]))  # across the side wall

    def oracle(self, scene: Scene) -> Action | None:
        world = scene.world
        inside_now = [b for b in self.blocks if self._in_zone(scene, b)]
        if len(inside_now) >= self.target_count:
            return None
        for b in self.blocks:  # finish the block under way first
            if b.body_id in self._routes and b not in inside_now:
                return self._next_push(scene, b)
        used = [self._routes[b.body_id][0] for b in inside_now if b.body_id in self._routes]
        slot_x = next(x for x in SLOT_XS if x not in used)
        todo = sorted((b for b in self.blocks if b not in inside_now), key=lambda b: -abs(world.xy(b.body_id)[1]))
        for b in todo:
            lane_y = self._lane(scene, b, slot_x)
            if lane_y is not None:
                self._routes[b.body_id] = [slot_x, lane_y, 0]
                return self._next_push(scene, b)
        side = 1.0 if world.xy(todo[0].body_id)[1] > 0 else -1.0
        self._routes[todo[0].body_id] = [slot_x, side * LANES[0], 0]
        return self._next_push(scene, todo[0])
