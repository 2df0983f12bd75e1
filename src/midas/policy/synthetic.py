"""Random but well-formed policy inputs, for tests and the speed benchmark (no simulator, no dataset).

`synthetic_sample` builds a `Sample` with random crops and a prompt holding one object placeholder and one
scene placeholder; `SyntheticEpisode` builds raw env structures (prompt assets, meta info, observations with
rectangular objects in the segmentation) so the closed-loop runner is exercised through the same
`midas.data.objects` extraction as a real env."""

from __future__ import annotations

from typing import Any

import numpy as np

from midas.contract import ACTION_HIGH, ACTION_LOW, IMAGE_SHAPE, VIEWS
from midas.data.objects import CROP_SIZE, ObjectView
from midas.data.sample import PromptAssetObjects, Sample
from midas.policy.config import PolicyConfig

PROMPT = "Put the {dragged_obj} into the {scene} and then stop."
FIRST_OBJ_ID = 5


def _yaw_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Yaw-only (x, y, z, w) quaternions with random sign: the dataset stores both q and -q."""
    theta = rng.uniform(0, 2 * np.pi, n)
    q = np.stack([np.zeros(n), np.zeros(n), np.sin(theta / 2), np.cos(theta / 2)], axis=-1)
    return (q * rng.choice([-1.0, 1.0], size=(n, 1))).astype(np.float32)


def _objects(rng: np.random.Generator, n: int, lead: tuple[int, ...] = ()) -> tuple[np.ndarray, ...]:
    v = len(VIEWS)
    crops = rng.integers(0, 256, (*lead, n, v, 3, CROP_SIZE, CROP_SIZE), dtype=np.uint8)
    bboxes = rng.uniform(0, 128, (*lead, n, v, 4)).astype(np.float32)
    mask = rng.random((*lead, n, v)) > 0.15
    mask[..., 0, 0] = True  # at least one visible object per image
    return crops, bboxes, mask


def synthetic_sample(
    rng: np.random.Generator, n_steps: int | None = None, n_objects: int | None = None, prompt: str = PROMPT
) -> Sample:
    t = int(n_steps if n_steps is not None else rng.integers(1, 4))
    n = int(n_objects if n_objects is not None else rng.integers(2, 5))
    obs_crops, obs_bboxes, obs_mask = _objects(rng, n, (t + 1,))
    assets = {}
    for name, kind, count in (("dragged_obj", "object", 1), ("scene", "scene", n)):
        crops, bboxes, mask = _objects(rng, count)
        assets[name] = PromptAssetObjects(kind, ObjectView(crops, bboxes, mask))
    actions = {
        "pose0_position": np.stack([rng.uniform(0.25, 0.75, t), rng.uniform(-0.5, 0.5, t)], -1).astype(np.float32),
        "pose0_rotation": np.tile(np.array([0, 0, 0, 1], np.float32), (t, 1)),
        "pose1_position": np.stack([rng.uniform(0.25, 0.75, t), rng.uniform(-0.5, 0.5, t)], -1).astype(np.float32),
        "pose1_rotation": _yaw_quaternions(rng, t),
    }
    return Sample(
        task="synthetic",
        prompt=prompt,
        prompt_assets=assets,
        obs_crops=obs_crops,
        obs_bboxes=obs_bboxes,
        obs_mask=obs_mask,
        ee=int(rng.integers(0, 2)),
        actions=actions,
    )


def _draw(rng: np.random.Generator, ids: list[int], background: int) -> tuple[dict, dict]:
    """Random RGB per view and a segmentation with one random rectangle per id."""
    h, w = IMAGE_SHAPE
    rgb, segm = {}, {}
    for view in VIEWS:
        rgb[view] = rng.integers(0, 256, (3, h, w), dtype=np.uint8)
        seg = np.full((h, w), background, np.uint8)
        for oid in ids:
            y, x = int(rng.integers(0, h - 12)), int(rng.integers(0, w - 12))
            seg[y : y + int(rng.integers(3, 12)), x : x + int(rng.integers(3, 12))] = oid
        segm[view] = seg
    return rgb, segm


class SyntheticEpisode:
    """Raw env-like prompt, prompt_assets, meta_info and a fresh observation per `observation()` call."""

    def __init__(self, rng: np.random.Generator, n_objects: int = 3) -> None:
        self.rng = rng
        self.obj_ids = list(range(FIRST_OBJ_ID, FIRST_OBJ_ID + n_objects))
        self.prompt = PROMPT
        rgb, segm = _draw(rng, [0], background=255)
        segm["obj_info"] = {"obj_id": 0, "obj_name": "block", "obj_color": "red"}
        scene_rgb, scene_segm = _draw(rng, self.obj_ids, background=0)
        scene_segm["obj_info"] = [{"obj_id": i, "obj_name": "block", "obj_color": "red"} for i in self.obj_ids]
        self.prompt_assets = {
            "dragged_obj": {"rgb": rgb, "segm": segm, "placeholder_type": "object"},
            "scene": {"rgb": scene_rgb, "segm": scene_segm, "placeholder_type": "scene"},
        }
        self.meta_info = {
            "action_bounds": {"low": ACTION_LOW.copy(), "high": ACTION_HIGH.copy()},
            "obj_id_to_info": {i: {"obj_name": "block"} for i in self.obj_ids},
            "end_effector_type": "suction",
        }

    def observation(self) -> dict[str, Any]:
        rgb, segm = _draw(self.rng, self.obj_ids, background=0)
        return {"rgb": rgb, "segm": segm, "ee": 0}


def tiny_config(**overrides: Any) -> PolicyConfig:
    """A policy small enough for unit tests on two CPU cores (the prompt LM is still the real MiniLM)."""
    base = dict(
        embed_dim=32, n_layers=1, n_heads=2, vit_width=16, vit_layers=1, vit_heads=2, head_hidden=32, dropout=0.0
    )
    return PolicyConfig(**{**base, **overrides})
