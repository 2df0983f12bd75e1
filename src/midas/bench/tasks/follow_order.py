"""T11 follow_order: "Stack objects in this order {frame_0} {frame_1} {frame_2}." (spec/vima-bench.md §2).

As in VIMA-Bench, one shape is drawn from the partition's dragged shapes (letters, flowers, crosses, rings, the
block...; L3's unseen shapes at L3) and three copies of it with three different textures stand in a line at
x = 0.5, y ∈ {-0.25, 0, 0.25}, unturned as the original's (SCENE_VERSION 9; before, each at a random yaw); each
is a pile of one. The demonstration makes 2 moves, each the top piece of one pile onto another spot, stacked or
empty (as the original's: every (from, to) with a piece to move), drawn uniformly from all 24 such sequences; the
frames show the three pieces only, before and after each move. One distractor of a different shape stands
elsewhere. Strict, and matched in xy only (0.1 m): every step must bring the next move's piece onto its pile's
spot, or the episode fails (imitation.StrictSequenceTask).

Every dragged shape stacks: the flat kit shapes and letters are prisms with convex-decomposed collision, and the
oracle lands each piece face-aligned on the top of the destination pile (measured: every shape of every level,
the oracle's stacks stand within 0.12 of a piece's height of their ideal levels, untilted)."""

from __future__ import annotations

from itertools import permutations

import numpy as np

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.tasks.base import Action, ObjectDraw, Scene, pick_place_action, symmetric_delta
from midas.bench.tasks.imitation import StrictSequenceTask, Target

SLOTS = ((0.5, -0.25), (0.5, 0.0), (0.5, 0.25))
N_MOVES = 2

Piles = tuple[tuple[int, ...], ...]  # piece indices per slot, bottom first


def stacking_moves(piles: Piles) -> list[tuple[int, int]]:
    """Every (from slot, to slot) that moves a pile's top piece to another slot, onto its pile or, where the slot is
    empty, onto the table: the original's moves. Until SCENE_VERSION 8 only non-empty destinations were drawn, and
    the release, which never saw a piece put on an empty spot, failed the original's sequences that do."""
    return [(i, j) for i, j in permutations(range(len(piles)), 2) if piles[i]]


def apply_move(piles: Piles, move: tuple[int, int]) -> Piles:
    i, j = move
    out = [list(p) for p in piles]
    out[j].append(out[i].pop())
    return tuple(tuple(p) for p in out)


def move_sequences(piles: Piles, n: int) -> list[list[tuple[int, int]]]:
    """All legal sequences of `n` moves from `piles` (24 for three single pieces and n = 2)."""
    if n == 0:
        return [[]]
    return [[m, *rest] for m in stacking_moves(piles) for rest in move_sequences(apply_move(piles, m), n - 1)]


class FollowOrder(StrictSequenceTask):
    name = "follow_order"
    oracle_max_steps = 4
    default_sets = {"dragged_shapes": S.DEFAULT_DRAGGED, "dragged_textures": X.BASE_ORDER}

    def reset(self, scene: Scene) -> None:
        shapes = self.shapes("dragged_shapes")
        shape = scene.choice(shapes)
        textures = self.textures("dragged_textures")
        chosen = []
        for _ in SLOTS:
            chosen.append(scene.choice(textures, exclude=chosen))
        size = shape.sample_size(scene.rng)
        self.pieces = []
        for xy, tex in zip(SLOTS, chosen):
            scene.reserve(xy, size)
            self.pieces.append(scene.spawn(shape, tex, size=size, xy=xy, yaw=0.0, fixed=False, role="dragged"))
        d_shape = scene.choice([s for s in shapes if s.name != shape.name])
        self.distractor = scene.spawn(d_shape, scene.choice(textures), fixed=False, role="distractor")

        piles: Piles = tuple((k,) for k in range(len(SLOTS)))
        sequences = move_sequences(piles, N_MOVES)
        self.moves = sequences[int(scene.rng.integers(len(sequences)))]
        history = [piles]
        for m in self.moves:
            history.append(apply_move(history[-1], m))
        self.history = history  # the piles before and after each move: what the frames show
        states = [self._state(p) for p in history]
        self.set_sequence(states[0], states[1:])
        self.prompt = "Stack objects in this order {frame_0} {frame_1} {frame_2}."
        self.prompt_assets = {f"frame_{i}": scene.scene_asset(self._draw(p, size)) for i, p in enumerate(history)}

    def oracle(self, scene: Scene) -> Action | None:
        """Put the next move's piece on the top piece of the destination pile, outlines lined up: landing a piece
        corner-first on a two-piece tower can topple it, and a letter turned against the one below it overhangs. An
        empty destination takes the piece on its spot, unturned."""
        if self.stage >= len(self.goals):
            return None
        world = scene.world
        for t in self.goals[self.stage]:
            if t.met(world, self.pos_eps * 0.5):
                continue
            pile = [b for b in self.pieces if b is not t.obj and np.hypot(*(world.xy(b.body_id) - t.xy)) < 0.03]
            if not pile:
                return pick_place_action(world, t.obj.body_id, t.xy)
            top = max(pile, key=lambda b: world.pose(b.body_id)[0][2])
            _, yaw = world.pose(t.obj.body_id)
            _, top_yaw = world.pose(top.body_id)
            delta = symmetric_delta(top_yaw - yaw, t.obj.shape.symmetry)
            return pick_place_action(world, t.obj.body_id, world.xy(top.body_id), delta)
        return None

    def _state(self, piles: Piles) -> tuple[Target, ...]:
        where = {k: SLOTS[s] for s, pile in enumerate(piles) for k in pile}
        return tuple(Target(b, where[k]) for k, b in enumerate(self.pieces))

    def _draw(self, piles: Piles, size: np.ndarray) -> list[ObjectDraw]:
        """The pieces as `piles` stacks them, unturned, where the original's frames put them: the bottom piece where
        it spawned (`ShapeSpec.spawn_lift` above the table, as the first observation shows it) and each level one
        nominal height (`size`'s z) above the one below. Until SCENE_VERSION 9 the bottom piece rested on the table
        and levels were the mesh's own height apart, 2.5-3 px lower in the front view."""
        out = []
        for s, pile in enumerate(piles):
            for level, k in enumerate(pile):
                b = self.pieces[k]
                z = b.shape.placed_centre(size, float(size[2]) * (level + 0.5))  # the original's origin heights
                out.append(ObjectDraw(b.shape, b.texture, size, SLOTS[s], 0.0, z=z))
        return out
