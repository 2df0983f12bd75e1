"""One trajectory as training and inference see it: the prompt, its objects, and per-step object slots.

This is the contract between the dataset reader (which produces it from HDF5 or from VIMA files), the training
objectives (which rewrite it, e.g. into an inverse-dynamics prompt) and the policy (whose collate turns a list of
them into padded tensors). It holds no full frames: only the object-centric view (`midas.data.objects`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from midas.contract import ACTION_HIGH, ACTION_LOW
from midas.data.objects import ObjectView


@dataclass
class PromptAssetObjects:
    """One placeholder of the prompt: its kind, its objects, a text stand-in for Modified FT, which
    observation slot shows each of its objects (`midas.data.objects.scene_slots`; the matching loss's targets),
    and, for an after-picture, the turn from its before-picture (`midas.data.reader`; the turn loss's targets)."""

    kind: str  # "object" | "scene"
    objects: ObjectView
    description: str | None = None  # e.g. "the red and blue stripe letter V"; None for scenes
    scene_slots: np.ndarray | None = None  # int64 (n_obj,): slot on the table, -1 none; None = unknown (inference)
    # bool (n_obj, TURN_CLASSES): the turn classes that show this object as turned from its before-picture (all False:
    # no target); None = unknown (inference, or not asked for)
    turn: np.ndarray | None = None


@dataclass
class Sample:
    """A trajectory of T actions and T+1 observations (the last one follows the final action).

    obs_crops:  uint8 (T+1, n_obj, n_views, 3, 32, 32)
    obs_bboxes: float32 (T+1, n_obj, n_views, 4)
    obs_mask:   bool (T+1, n_obj, n_views)
    actions:    ACTION_KEYS -> float32 (T, 2) positions / (T, 4) quaternions (x, y, z, w), env units
    """

    task: str
    prompt: str
    prompt_assets: dict[str, PromptAssetObjects]
    obs_crops: np.ndarray
    obs_bboxes: np.ndarray
    obs_mask: np.ndarray
    ee: int
    actions: dict[str, np.ndarray]
    action_low: np.ndarray = field(default_factory=ACTION_LOW.copy)
    action_high: np.ndarray = field(default_factory=ACTION_HIGH.copy)
    seed: int = -1
    partition: str = "train"

    @property
    def n_steps(self) -> int:
        return int(self.actions["pose0_position"].shape[0])

    def step_objects(self, t: int) -> ObjectView:
        return ObjectView(self.obs_crops[t], self.obs_bboxes[t], self.obs_mask[t])
