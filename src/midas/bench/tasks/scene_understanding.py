"""T2 scene_understanding: "Put the <DRAGGED TEXTURE NAME> object in {scene} into the <BASE TEXTURE NAME> object."
(spec/vima-bench.md §2).

Texture names are prompt text (§11.1); the scene image says *which* object of that texture is meant. Half the
time the workspace distractor shares the dragged texture on another shape, so the text alone is ambiguous and the
scene image is needed; otherwise it is a second base-shaped (fixed) object in another texture, so the base texture
word is needed. Rules: PutIntoTask's (the distractor rule covers the wrong-texture base)."""

from __future__ import annotations

from midas.bench.tasks.base import ObjectDraw, Scene
from midas.bench.tasks.visual_manipulation import PUT_INTO_SETS, PutIntoTask


class SceneUnderstanding(PutIntoTask):
    name = "scene_understanding"
    oracle_max_steps = 3
    default_sets = PUT_INTO_SETS

    def reset(self, scene: Scene) -> None:
        dragged_shapes, base_shapes = self.shapes("dragged_shapes"), self.shapes("base_shapes")
        dragged_tex, base_tex = self.textures("dragged_textures"), self.textures("base_textures")
        base_shape, base_texture = scene.choice(base_shapes), scene.choice(base_tex)
        shape, texture = scene.choice(dragged_shapes), scene.choice(dragged_tex, exclude=[base_texture])
        base = scene.spawn(base_shape, base_texture, fixed=True, role="base")
        dragged = scene.spawn(shape, texture, fixed=False, role="dragged")
        if scene.rng.random() < 0.5:
            distractor = scene.spawn(
                scene.choice(dragged_shapes, exclude=[shape]), texture, fixed=False, role="distractor"
            )
        else:
            other = scene.choice(base_tex, exclude=[base_texture])
            distractor = scene.spawn(base_shape, other, fixed=True, role="distractor")
        self.setup_put(scene, base, [dragged], [distractor])
        # The scene image: the dragged object where it stands plus one object of another texture, drawn only there.
        s_shape = scene.choice(dragged_shapes)
        s_size = s_shape.sample_size(scene.rng)
        s_xy = scene.sample_xy(s_size, reserve=False)
        s_texture = scene.choice(dragged_tex, exclude=[texture])
        shown = [ObjectDraw.of(dragged, scene.world), ObjectDraw(s_shape, s_texture, s_size, s_xy, scene.yaw())]
        self.prompt = f"Put the {texture.name} object in {{scene}} into the {base_texture.name} object."
        self.prompt_assets = {"scene": scene.scene_asset(shown)}
