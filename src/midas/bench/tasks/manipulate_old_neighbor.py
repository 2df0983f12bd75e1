"""T16 manipulate_old_neighbor: "First put {dragged_obj} into {base_obj} then put the object that was previously at
its <DIR> into the same {base_obj}." (spec/vima-bench.md §2).

Five objects stand on a 3 × 2 grid (one cell empty) and the base at (0.5, 0.25). The neighbour is named by where it
stood relative to the first object, so the agent has to remember the layout after the first move. Directions are
grid terms: north = smaller x, south = larger x, west = smaller y, east = larger y."""

from __future__ import annotations

import numpy as np

from midas.bench.tasks.base import ObjectDraw, SamplingError, Scene
from midas.bench.tasks.visual_manipulation import PUT_INTO_SETS, PutIntoTask

ROWS_X = (0.375, 0.5, 0.625)
COLS_Y = (-0.25, 0.0)
BASE_XY = (0.5, 0.25)
DIRECTIONS = {"north": (-1, 0), "south": (1, 0), "west": (0, -1), "east": (0, 1)}
N_OBJECTS = 5
# Rows are 0.125 m apart; the objects are drawn at most 0.12 m wide (the original's meshes, `shapes.drawn_size`) and
# turned by a multiple of 90°, so neighbours never start interpenetrating.


class ManipulateOldNeighbor(PutIntoTask):
    name = "manipulate_old_neighbor"
    oracle_max_steps = 4
    default_sets = PUT_INTO_SETS

    def reset(self, scene: Scene) -> None:
        cells = [(r, c) for r in range(len(ROWS_X)) for c in range(len(COLS_Y))]
        empty = cells[int(scene.rng.integers(len(cells)))]
        filled = [cell for cell in cells if cell != empty]
        # Every (first object, direction) whose neighbouring cell holds an object is a valid instruction.
        options = [
            (cell, word)
            for cell in filled
            for word, (dr, dc) in DIRECTIONS.items()
            if (cell[0] + dr, cell[1] + dc) in filled
        ]
        first_cell, word = options[int(scene.rng.integers(len(options)))]
        dr, dc = DIRECTIONS[word]
        neighbour_cell = (first_cell[0] + dr, first_cell[1] + dc)
        roles = {first_cell: "dragged", neighbour_cell: "neighbor"}
        shapes, textures = self.shapes("dragged_shapes"), self.textures("dragged_textures")
        pairs = [(s, t) for s in shapes for t in textures]
        if len(pairs) < N_OBJECTS:
            raise SamplingError("fewer distinct shape/texture pairs than grid objects")
        picks = scene.rng.choice(len(pairs), size=N_OBJECTS, replace=False)
        base_shape, base_texture = (
            scene.choice(self.shapes("base_shapes")),
            scene.choice(self.textures("base_textures")),
        )
        base_size, base_yaw = base_shape.sample_size(scene.rng), scene.yaw()
        by_cell = {}
        for cell, k in zip(filled, picks):
            shape, texture = pairs[int(k)]
            size = shape.sample_size(scene.rng)
            yaw = float(scene.rng.integers(4)) * np.pi / 2
            xy = (ROWS_X[cell[0]], COLS_Y[cell[1]])
            role = roles.get(cell, "distractor")
            by_cell[cell] = scene.spawn(shape, texture, fixed=False, role=role, size=size, xy=xy, yaw=yaw)
        # The base after the grid, as the original spawns it: the spawn order is the order of the policy's object
        # slots (`obj_id_to_info`).
        base = scene.spawn(base_shape, base_texture, fixed=True, role="base", size=base_size, xy=BASE_XY, yaw=base_yaw)
        first, neighbour = by_cell[first_cell], by_cell[neighbour_cell]
        self.first, self.neighbour = first, neighbour
        self.setup_put(scene, base, [first, neighbour], [o for cell, o in by_cell.items() if cell not in roles])
        self.prompt = (
            "First put {dragged_obj} into {base_obj} then put the object that was previously at its "
            f"{word} into the same {{base_obj}}."
        )
        self.prompt_assets = {
            "dragged_obj": scene.object_asset(ObjectDraw(first.shape, first.texture, first.size)),
            "base_obj": scene.object_asset(ObjectDraw(base.shape, base.texture, base.size)),
        }

    def check(self, scene: Scene) -> tuple[bool, bool]:
        """PutIntoTask's rules (goals met for good, the distractor rule over the three other grid objects) and the
        original's order rule: the neighbour's goal met while the first object's is not is a failure (both in
        one step is not)."""
        success, failure = super().check(scene)
        first_met, neighbour_met = self.placed.met
        if neighbour_met and not first_met:
            return False, True
        return success, failure
