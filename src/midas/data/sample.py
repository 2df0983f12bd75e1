"""One trajectory as training and inference see it: the prompt, its objects, and per-step object slots.

This is the contract between the dataset reader (which produces it from HDF5 or from VIMA files), the training
objectives (which rewrite it, e.g. into an inverse-dynamics prompt) and the policy (whose collate turns a list of
them into padded tensors). It holds no full frames: only the object-centric view (`midas.data.objects`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from midas.data.objects import ObjectView

ACTION_KEYS = ("pose0_position", "pose0_rotation", "pose1_position", "pose1_rotation")
# A rotation is given as any quaternion q and means q / |q|: pybullet builds rotations that way, and VIMA's decoder
# relies on it (w = 1 decodes to 0.96). Below this norm q has no usable direction (the zero quaternion is NaN in
# pybullet), so the env refuses it and the action tokenizer never decodes one. The smallest norm a decoded grid
# value can have is 0.04, so 0.1 keeps every meaningful decode and refuses only near-zero ones.
MIN_QUATERNION_NORM = 0.1


def is_rotation(q: np.ndarray) -> np.ndarray:
    """Per quaternion (last axis of 4), whether it names a rotation: finite and of norm >= MIN_QUATERNION_NORM."""
    q = np.asarray(q, np.float64)
    return np.all(np.isfinite(q), axis=-1) & (np.linalg.norm(q, axis=-1) >= MIN_QUATERNION_NORM)


@dataclass
class PromptAssetObjects:
    """One placeholder of the prompt: its kind, its objects, and a text stand-in for Modified FT."""

    kind: str  # "object" | "scene"
    objects: ObjectView
    description: str | None = None  # e.g. "the red and blue stripe letter V"; None for scenes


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
    action_low: np.ndarray = field(default_factory=lambda: np.array([0.25, -0.5], np.float32))
    action_high: np.ndarray = field(default_factory=lambda: np.array([0.75, 0.5], np.float32))
    seed: int = -1
    partition: str = "train"

    @property
    def n_steps(self) -> int:
        return int(self.actions["pose0_position"].shape[0])

    def step_objects(self, t: int) -> ObjectView:
        return ObjectView(self.obs_crops[t], self.obs_bboxes[t], self.obs_mask[t])
