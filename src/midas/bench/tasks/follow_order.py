"""T11 follow_order: "Stack objects in this order {frame_0} {frame_1} {frame_2}." (spec/vima-bench.md §2).

Three blocks with three different textures stand in a line at x = 0.5, y ∈ {-0.25, 0, 0.25}; each is a pile of
one. The demonstration makes 2 stacking moves (the top block of one pile onto another, non-empty pile), drawn
uniformly from all 12 legal sequences; the frames show the blocks only, before and after each move. One
distractor of a different shape stands elsewhere. Strict, and matched in xy only (0.1 m): a block stacked in the
wrong order lands on the wrong pile's spot, which is neither the next goal nor the state already reached.

The stacked objects are always blocks (stacking letters is not physically stable); the partition's dragged
shapes feed the distractor, which is where L3's unseen shapes appear."""

from __future__ import annotations

from itertools import permutations

import numpy as np

from midas.bench.assets import get_shape
from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.tasks.base import Action, ObjectDraw, Scene, pick_place_action, symmetric_delta
from midas.bench.tasks.imitation import StrictSequenceTask, Target

SLOTS = ((0.5, -0.25), (0.5, 0.0), (0.5, 0.25))
N_MOVES = 2

Piles = tuple[tuple[int, ...], ...]  # block indices per slot, bottom first


def stacking_moves(piles: Piles) -> list[tuple[int, int]]:
    """Every (from slot, to slot) that puts a pile's top block onto another non-empty pile."""
    return [(i, j) for i, j in permutations(range(len(piles)), 2) if piles[i] and piles[j]]


def apply_move(piles: Piles, move: tuple[int, int]) -> Piles:
    i, j = move
    out = [list(p) for p in piles]
    out[j].append(out[i].pop())
    return tuple(tuple(p) for p in out)


def move_sequences(piles: Piles, n: int) -> list[list[tuple[int, int]]]:
    """All legal sequences of `n` stacking moves from `piles` (12 for three single blocks and n = 2)."""
    if n == 0:
        return [[]]
    return [[m, *rest] for m in stacking_moves(piles) for rest in move_sequences(apply_move(piles, m), n - 1)]


class FollowOrder(StrictSequenceTask):
    name = "follow_order"
    oracle_max_steps = 4
    default_sets = {"dragged_shapes": S.DEFAULT_DRAGGED, "dragged_textures": X.BASE_ORDER}

    def reset(self, scene: Scene) -> None:
        block = get_shape("block")
        textures = self.textures("dragged_textures")
        chosen = []
        for _ in SLOTS:
            chosen.append(scene.choice(textures, exclude=chosen))
        size = block.sample_size(scene.rng)
        yaws = [scene.yaw() for _ in SLOTS]
        self.blocks = []
        for xy, tex, yaw in zip(SLOTS, chosen, yaws):
            scene.reserve(xy, size)
            self.blocks.append(scene.spawn(block, tex, size=size, xy=xy, yaw=yaw, fixed=False, role="dragged"))
        d_shape = scene.choice([s for s in self.shapes("dragged_shapes") if s.name != block.name])
        self.distractor = scene.spawn(d_shape, scene.choice(textures), fixed=False, role="distractor")

        piles: Piles = tuple((k,) for k in range(len(SLOTS)))
        sequences = move_sequences(piles, N_MOVES)
        self.moves = sequences[int(scene.rng.integers(len(sequences)))]
        history = [piles]
        for m in self.moves:
            history.append(apply_move(history[-1], m))
        states = [self._state(p) for p in history]
        self.set_sequence(states[0], states[1:])
        self.prompt = "Stack objects in this order {frame_0} {frame_1} {frame_2}."
        self.prompt_assets = {f"frame_{i}": scene.scene_asset(self._draw(p, size, yaws)) for i, p in enumerate(history)}

    def oracle(self, scene: Scene) -> Action | None:
        """Put the next move's block on the top block of the destination pile, faces lined up: landing a block
        corner-first on a two-block tower can topple it."""
        if self.stage >= len(self.goals):
            return None
        world = scene.world
        for t in self.goals[self.stage]:
            if t.met(world, self.pos_eps * 0.5):
                continue
            pile = [b for b in self.blocks if b is not t.obj and np.hypot(*(world.xy(b.body_id) - t.xy)) < 0.03]
            top = max(pile, key=lambda b: world.pose(b.body_id)[0][2])
            _, yaw = world.pose(t.obj.body_id)
            _, top_yaw = world.pose(top.body_id)
            delta = symmetric_delta(top_yaw - yaw, t.obj.shape.symmetry)
            return pick_place_action(world, t.obj.body_id, world.xy(top.body_id), delta)
        return None

    def _state(self, piles: Piles) -> tuple[Target, ...]:
        where = {k: SLOTS[s] for s, pile in enumerate(piles) for k in pile}
        return tuple(Target(b, where[k]) for k, b in enumerate(self.blocks))

    def _draw(self, piles: Piles, size, yaws: list[float]) -> list[ObjectDraw]:
        """The blocks as `piles` stacks them (each keeps its starting yaw; levels are one block high apart)."""
        out = []
        for s, pile in enumerate(piles):
            for level, k in enumerate(pile):
                b = self.blocks[k]
                out.append(ObjectDraw(b.shape, b.texture, size, SLOTS[s], yaws[k], z=size[2] * (level + 0.5)))
        return out
