"""T14 same_texture (old name same_color): "Put all objects with the same texture as {base_obj} into it."
(spec/vima-bench.md §2), and the "put every match into the base" machinery T15 reuses.

Two objects share the base's texture (any shapes), one distractor has another texture. Both matches must end
within 0.125 m of the base centre (0.0875 m for a bowl, which is smaller); the oracle stacks them on the centre."""

from __future__ import annotations

from collections.abc import Sequence

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.tasks.base import ObjectDraw, Scene
from midas.bench.tasks.visual_manipulation import PutIntoTask
from midas.bench.world import WorldObject

N_MATCHES = 2
BOWL_EPS = 0.0875


def shorter_block_for_block(names: Sequence[str]) -> tuple[str, ...]:
    """T14/T15 use the flat "shorter block" in place of the cube (§4): two matches stacked in one base stay low."""
    return tuple("shorter block" if n == "block" else n for n in names)


class PutAllMatching(PutIntoTask):
    """Every object that matches the base on some attribute goes into it; the rest are distractors."""

    oracle_max_steps = 4
    pos_eps = 0.125

    def setup_matching(
        self, scene: Scene, base: WorldObject, matches: list[WorldObject], distractors: list[WorldObject]
    ) -> None:
        # VIMA lowers ε to 0.0875 m once a bowl has been drawn and keeps it for every later episode of the task
        # object (§11.7); we decide it per episode, so an episode's outcome depends on its seed alone.
        self.pos_eps = BOWL_EPS if base.shape.name == "bowl" else type(self).pos_eps
        self.setup_put(scene, base, matches, distractors)
        self.prompt_assets = {"base_obj": scene.object_asset(ObjectDraw(base.shape, base.texture, base.size))}


class SameTexture(PutAllMatching):
    name = "same_texture"
    aliases = ("same_color",)
    default_sets = {
        "dragged_shapes": shorter_block_for_block(S.DEFAULT_DRAGGED),
        "base_shapes": S.DEFAULT_BASE,
        "dragged_textures": X.DEFAULT_DRAGGED,
        "base_textures": X.DEFAULT_BASE,
    }

    def reset(self, scene: Scene) -> None:
        shapes = self.shapes("dragged_shapes")
        texture = scene.choice(self.textures("base_textures"))
        base = scene.spawn(scene.choice(self.shapes("base_shapes")), texture, fixed=True, role="base")
        matches = [scene.spawn(scene.choice(shapes), texture, fixed=False, role="dragged") for _ in range(N_MATCHES)]
        other = scene.choice(self.textures("dragged_textures"), exclude=[texture])
        distractor = scene.spawn(scene.choice(shapes), other, fixed=False, role="distractor")
        self.setup_matching(scene, base, matches, [distractor])
        self.prompt = "Put all objects with the same texture as {base_obj} into it."
