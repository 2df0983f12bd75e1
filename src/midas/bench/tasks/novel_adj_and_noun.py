"""T8 novel_adj_and_noun: T6's made-up adjective plus T7's made-up nouns (spec/vima-bench.md §2).

"This is a <N1> {dragged_obj}." and "This is a <N2> {base_obj}." (random order), the three T6 demo sentences, then
"Put the <ADV><ADJ> <N1> into the <N2>." Nothing in the final sentence is an image, so the agent must chain both
bindings. Two geometric distractors (shapes unlike the target's and the base's, any texture) join the T6 set."""

from __future__ import annotations

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.tasks.base import Scene
from midas.bench.tasks.novel_adj import NovelAdj, without_block
from midas.bench.tasks.novel_noun import definitions

N_GEOMETRIC = 2


class NovelAdjAndNoun(NovelAdj):
    name = "novel_adj_and_noun"
    oracle_max_steps = 3
    default_sets = {
        "dragged_shapes": without_block(S.DEFAULT_DRAGGED),
        "base_shapes": S.DEFAULT_BASE,
        "dragged_textures": X.T6_DEFAULT_DRAGGED,
        "base_textures": X.DEFAULT_BASE,
    }

    def reset(self, scene: Scene) -> None:
        a = self.adjective_scene(scene)
        textures = self.textures("dragged_textures") + self.textures("base_textures")
        unlike = [a.target.shape, a.base.shape]
        geometric = [
            scene.spawn(
                scene.choice(self.shapes("dragged_shapes"), exclude=unlike),
                scene.choice(textures),
                fixed=False,
                role="distractor",
            )
            for _ in range(N_GEOMETRIC)
        ]
        self.setup_put(scene, a.base, [a.target], [a.twin, *geometric])
        n1, n2, defs = definitions(scene, "dragged_obj")
        self.prompt = f"{defs} {a.demos} Put the {a.phrase} {n1} into the {n2}."
        self.prompt_assets = a.assets
