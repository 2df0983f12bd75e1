"""T15 same_shape (old name same_profile): "Put all objects with the same profile as {base_obj} into it."
(spec/vima-bench.md §2).

Profiles group shapes by outline: square-like (block, shorter block, pallet, frame, container, square) and
circle-like (bowl, ring, round, pan, disk). Two targets share the base's profile (possibly the same shape), one
distractor does not; the rest works as T14."""

from __future__ import annotations

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.tasks.base import SamplingError, Scene
from midas.bench.tasks.same_texture import N_MATCHES, PutAllMatching, shorter_block_for_block


class SameShape(PutAllMatching):
    name = "same_shape"
    aliases = ("same_profile",)
    default_sets = {
        "dragged_shapes": shorter_block_for_block(S.DEFAULT_DRAGGED),
        "base_shapes": S.DEFAULT_BASE,
        "dragged_textures": X.DEFAULT_DRAGGED,
        "base_textures": X.DEFAULT_BASE,
    }

    def reset(self, scene: Scene) -> None:
        shapes, textures = self.shapes("dragged_shapes"), self.textures("dragged_textures")
        # Only bases whose profile some dragged shape shares can have two targets.
        bases = [b for b in self.shapes("base_shapes") if any(s.profile == b.profile for s in shapes)]
        if not bases:
            raise SamplingError("no dragged shape shares a profile with any base shape")
        base_shape = scene.choice(bases)
        base = scene.spawn(base_shape, scene.choice(self.textures("base_textures")), fixed=True, role="base")
        same = [s for s in shapes if s.profile == base_shape.profile]
        targets = [
            scene.spawn(scene.choice(same), scene.choice(textures), fixed=False, role="dragged")
            for _ in range(N_MATCHES)
        ]
        different = [s for s in shapes if s.profile != base_shape.profile]
        distractor = scene.spawn(scene.choice(different), scene.choice(textures), fixed=False, role="distractor")
        self.setup_matching(scene, base, targets, [distractor])
        self.prompt = "Put all objects with the same profile as {base_obj} into it."
