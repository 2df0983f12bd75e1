"""T6 novel_adj: three demo sentences "{demo_blicker_obj_k} is <ADJ> than {demo_less_blicker_obj_k}." define a
made-up adjective, then "Put the <ADV><ADJ> {dragged_obj} into the {base_obj}." (spec/vima-bench.md §2).

The adjective means shorter, taller, lighter colour or darker colour. The workspace holds the target, its
"confusion twin" (same shape, opposite property) and a base. The dragged and base images are neutral grey at the
nominal size, so only the demos tell which twin is meant. "less " (half the time) flips the target to the twin
without the property."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from midas.bench.assets import TextureSpec, get_texture
from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.tasks.base import ObjectDraw, SamplingError, Scene
from midas.bench.tasks.visual_manipulation import PutIntoTask
from midas.bench.world import WorldObject

ADJECTIVES = ("daxer", "blicker", "modier", "kobar")
PROPERTIES = ("shorter", "taller", "lighter", "darker")
SHORT_Z_SCALE = (0.3, 0.4)
TALL_Z_OFFSET = 2.0  # the tall z-scale is the short one + 2.0
N_DEMOS = 3


def without_block(names: Sequence[str]) -> tuple[str, ...]:
    """The shape sets of T6/T8 (and, per §4, T17) without the cube: scaled to the tall variant it becomes a tower."""
    return tuple(n for n in names if n != "block")


@dataclass
class Variant:
    """One version of a shape: its texture and (possibly z-scaled) size."""

    texture: TextureSpec
    size: np.ndarray


@dataclass
class AdjectiveScene:
    """What T8 reuses from T6's generation: the spawned objects and the demo part of the prompt."""

    base: WorldObject
    target: WorldObject
    twin: WorldObject
    phrase: str  # "<ADV><ADJ>", e.g. "less daxer"
    demos: str  # the three demo sentences
    assets: dict[str, dict]


class NovelAdj(PutIntoTask):
    name = "novel_adj"
    oracle_max_steps = 3
    default_sets = {
        "dragged_shapes": without_block(S.DEFAULT_DRAGGED),
        "base_shapes": S.DEFAULT_BASE,
        "dragged_textures": X.T6_DEFAULT_DRAGGED,
        "base_textures": X.DEFAULT_BASE,
    }

    def variants(self, scene: Scene, size: np.ndarray, prop: str) -> tuple[Variant, Variant]:
        """(with the property, without it) versions of an object of nominal `size`: the "blicker" one first."""
        textures = self.textures("dragged_textures")
        if prop in ("shorter", "taller"):
            texture = scene.choice(textures)
            k = float(scene.rng.uniform(*SHORT_Z_SCALE))
            short, tall = size * (1, 1, k), size * (1, 1, k + TALL_Z_OFFSET)
            pair = (Variant(texture, tall), Variant(texture, short))
            return pair if prop == "taller" else pair[::-1]
        names = {t.name for t in textures}
        lights = [t for t in textures if not t.dark and f"dark {t.name}" in names]
        if not lights:
            raise SamplingError("colour adjectives need a texture whose dark version is also in the set")
        light = scene.choice(lights)
        pair = (Variant(light, size), Variant(get_texture(f"dark {light.name}"), size))
        return pair if prop == "lighter" else pair[::-1]

    def adjective_scene(self, scene: Scene) -> AdjectiveScene:
        dragged_shapes = self.shapes("dragged_shapes")
        adj, prop = scene.choice(ADJECTIVES), scene.choice(PROPERTIES)
        less = bool(scene.rng.random() < 0.5)
        base_shape, base_texture = (
            scene.choice(self.shapes("base_shapes")),
            scene.choice(self.textures("base_textures")),
        )
        base = scene.spawn(base_shape, base_texture, fixed=True, role="base")
        shape = scene.choice(dragged_shapes)
        nominal = shape.sample_size(scene.rng)
        blicker, less_blicker = self.variants(scene, nominal, prop)
        goal, other = (less_blicker, blicker) if less else (blicker, less_blicker)
        target = scene.spawn(shape, goal.texture, size=goal.size, fixed=False, role="dragged")
        twin = scene.spawn(shape, other.texture, size=other.size, fixed=False, role="distractor")
        # Demo shapes differ from the target's where the set allows, so the demos teach the word, not the object.
        pool = [s for s in dragged_shapes if s != shape] or dragged_shapes
        picks = scene.rng.choice(len(pool), size=N_DEMOS, replace=len(pool) < N_DEMOS)
        sentences, assets = [], {}
        for k, idx in enumerate(picks, start=1):
            demo_shape = pool[int(idx)]
            more, fewer = self.variants(scene, demo_shape.sample_size(scene.rng), prop)
            assets[f"demo_blicker_obj_{k}"] = scene.object_asset(ObjectDraw(demo_shape, more.texture, more.size))
            assets[f"demo_less_blicker_obj_{k}"] = scene.object_asset(ObjectDraw(demo_shape, fewer.texture, fewer.size))
            sentences.append(f"{{demo_blicker_obj_{k}}} is {adj} than {{demo_less_blicker_obj_{k}}}.")
        # Grey at the nominal size: neither colour nor height may give the answer away.
        assets["dragged_obj"] = scene.object_asset(ObjectDraw(shape, goal.texture, nominal, grey=True))
        assets["base_obj"] = scene.object_asset(ObjectDraw(base_shape, base_texture, base.size, grey=True))
        phrase = f"less {adj}" if less else adj
        return AdjectiveScene(base, target, twin, phrase, " ".join(sentences), assets)

    def reset(self, scene: Scene) -> None:
        a = self.adjective_scene(scene)
        self.setup_put(scene, a.base, [a.target], [a.twin])
        self.prompt = f"{a.demos} Put the {a.phrase} {{dragged_obj}} into the {{base_obj}}."
        self.prompt_assets = a.assets
