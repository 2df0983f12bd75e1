"""T7 novel_noun: "This is a <N1> {dragged_obj_1}. This is a <N2> {base_obj}. Put a <N1> into a <N2>."
(spec/vima-bench.md §2).

Generated like T1, but the objects are named by made-up nouns that the definition sentences (in random order)
bind to images. The images are neutral grey so that only shape carries the binding, and the distractor shares a
shape with neither object, so the binding is never ambiguous."""

from __future__ import annotations

from midas.bench.tasks.base import ObjectDraw, SamplingError, Scene
from midas.bench.tasks.visual_manipulation import PUT_INTO_SETS, PutIntoTask

NOUNS = ("dax", "blicket", "wug", "zup")


def definitions(scene: Scene, dragged_key: str) -> tuple[str, str, str]:
    """Two different nouns and their definition sentences in random order: (N1, N2, "This is a ... .")."""
    n1, n2 = (str(w) for w in scene.rng.choice(NOUNS, size=2, replace=False))
    sentences = [f"This is a {n1} {{{dragged_key}}}.", f"This is a {n2} {{base_obj}}."]
    if scene.rng.random() < 0.5:
        sentences.reverse()
    return n1, n2, " ".join(sentences)


class NovelNoun(PutIntoTask):
    name = "novel_noun"
    oracle_max_steps = 3
    default_sets = PUT_INTO_SETS

    def reset(self, scene: Scene) -> None:
        dragged_shapes, base_shapes = self.shapes("dragged_shapes"), self.shapes("base_shapes")
        dragged_tex, base_tex = self.textures("dragged_textures"), self.textures("base_textures")
        base_shape, base_texture = scene.choice(base_shapes), scene.choice(base_tex)
        base = scene.spawn(base_shape, base_texture, fixed=True, role="base")
        shape, texture = scene.choice(dragged_shapes), scene.choice(dragged_tex)
        dragged = scene.spawn(shape, texture, fixed=False, role="dragged")
        pairs = [
            (s, t) for s in dragged_shapes + base_shapes if s not in (shape, base_shape) for t in dragged_tex + base_tex
        ]
        if not pairs:
            raise SamplingError("no distractor shape differs from both the dragged object and the base")
        d_shape, d_tex = pairs[int(scene.rng.integers(len(pairs)))]
        distractor = scene.spawn(d_shape, d_tex, fixed=d_shape in base_shapes, role="distractor")
        self.setup_put(scene, base, [dragged], [distractor])
        n1, n2, defs = definitions(scene, "dragged_obj_1")
        self.prompt = f"{defs} Put a {n1} into a {n2}."
        self.prompt_assets = {
            "dragged_obj_1": scene.object_asset(ObjectDraw(shape, texture, dragged.size, grey=True)),
            "base_obj": scene.object_asset(ObjectDraw(base_shape, base_texture, base.size, grey=True)),
        }
