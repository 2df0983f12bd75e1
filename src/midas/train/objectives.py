"""Training objectives as Sample rewrites, plus the paper's data tricks (spec/midas.md, Algorithm 1 and Sec. 5).

Every objective minimises the policy's own autoregressive loss; they differ only in which prompt the policy sees
and which attention it uses, so they are expressed as pure functions Sample -> Sample (run in DataLoader
workers) plus the attention mode passed to `Policy.forward`:

* imitation: the original multimodal prompt (multi-task fine-tuning).
* inverse_dynamics: `Follow this motion: {frame_0} ... {frame_T}.`, each frame a *scene* placeholder made of the
  trajectory's own observation objects; targets stay the true actions, so the policy must infer a_t from
  (o_t, o_{t+1}) — the pretraining task that transfers to motion-following prompts.
* masked: the same targets with BERT-style attention (the ablation; the policy replaces the prompt itself).

Baselines' independent action heads come from the policy variant, not from here.

All randomness comes from an explicit numpy Generator, seeded per (seed, epoch, index) by the trainer, so a
sample's augmentation is the same whichever worker builds it and after a resume."""

from __future__ import annotations

import dataclasses

import numpy as np

from midas.data.objects import ObjectView
from midas.data.sample import PromptAssetObjects, Sample

MOTION_PREFIX = "Follow this motion:"


def frame_name(i: int) -> str:
    return f"frame_{i}"


def inverse_dynamics_sample(sample: Sample) -> Sample:
    """Rewrite a trajectory of T actions into the motion-following task: T+1 scene placeholders (one per
    observation o_0..o_T), the same actions as targets, the same observations as the policy's stream. Each frame's
    objects are the table's own slots, so the matching loss has a target for every one of them."""
    n_obs = sample.obs_crops.shape[0]
    names = [frame_name(i) for i in range(n_obs)]
    prompt = f"{MOTION_PREFIX} " + " ".join(f"{{{n}}}" for n in names) + "."
    slots = np.arange(sample.obs_crops.shape[1])  # frame i's slot k is the table's slot k, moved
    assets = {n: PromptAssetObjects("scene", sample.step_objects(i), scene_slots=slots) for i, n in enumerate(names)}
    return dataclasses.replace(sample, prompt=prompt, prompt_assets=assets)


def modified_ft(sample: Sample, prob: float, rng: np.random.Generator) -> Sample:
    """Modified FT: each *object* placeholder that has a description is, with probability `prob`, replaced in
    the prompt text by that description (and dropped from the assets). Scene placeholders are never touched:
    a scene has no faithful one-phrase description, and the paper keeps them as images."""
    if prob <= 0.0:
        return sample
    prompt, assets = sample.prompt, dict(sample.prompt_assets)
    for name, asset in sample.prompt_assets.items():
        token = f"{{{name}}}"
        if asset.kind != "object" or not asset.description or token not in prompt:
            continue
        if rng.random() < prob:
            prompt = prompt.replace(token, asset.description)
            del assets[name]
    return dataclasses.replace(sample, prompt=prompt, prompt_assets=assets)


def _jitter_crops(crops: np.ndarray, strength: float, grayscale_prob: float, rng: np.random.Generator) -> np.ndarray:
    """Colour jitter (brightness, contrast, saturation) then random grayscale, on (..., 3, H, W) uint8 crops.
    One draw per placeholder so all objects of an image change consistently, as they would with a whole-image
    transform."""
    x = crops.astype(np.float32)
    b, c, s = (1.0 + rng.uniform(-strength, strength, 3)).astype(np.float32)
    x = x * b
    mean = x.mean(axis=(-3, -2, -1), keepdims=True)
    x = (x - mean) * c + mean
    gray = 0.299 * x[..., 0:1, :, :] + 0.587 * x[..., 1:2, :, :] + 0.114 * x[..., 2:3, :, :]
    x = (x - gray) * s + gray
    if rng.random() < grayscale_prob:
        gray = 0.299 * x[..., 0:1, :, :] + 0.587 * x[..., 1:2, :, :] + 0.114 * x[..., 2:3, :, :]
        x = np.broadcast_to(gray, x.shape)
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


def augment_prompt_images(sample: Sample, strength: float, grayscale_prob: float, rng: np.random.Generator) -> Sample:
    """Colour jitter and grayscale on prompt crops only: observations stay as the robot will see them."""
    assets = {}
    for name, a in sample.prompt_assets.items():
        o = a.objects
        assets[name] = dataclasses.replace(
            a, objects=ObjectView(_jitter_crops(o.crops, strength, grayscale_prob, rng), o.bboxes, o.mask)
        )
    return dataclasses.replace(sample, prompt_assets=assets)


def shift_bboxes(sample: Sample, max_shift: float, rng: np.random.Generator) -> Sample:
    """One random (dx, dy) added to every bounding-box centre of the trajectory — all observation steps and
    all prompt images — so relative geometry (what a motion prompt encodes) is unchanged while absolute
    positions cannot be memorised."""
    if max_shift <= 0.0:
        return sample
    shift = np.zeros(4, np.float32)
    shift[:2] = rng.uniform(-max_shift, max_shift, 2)
    assets = {
        n: dataclasses.replace(a, objects=ObjectView(a.objects.crops, a.objects.bboxes + shift, a.objects.mask))
        for n, a in sample.prompt_assets.items()
    }
    return dataclasses.replace(sample, obs_bboxes=sample.obs_bboxes + shift, prompt_assets=assets)


@dataclasses.dataclass(frozen=True)
class SampleTransform:
    """What one stage does to each training sample, in order: objective rewrite, Modified FT, augmentation.

    Pretraining rewrites first so the shift reaches the frames of the motion prompt too (they are the
    trajectory's own observations). `inverse_dynamics_prob` rewrites a training sample with that chance instead of
    always: fine-tuning that keeps a share of the pretraining task, so reading the place from the frames is not
    unlearnt. Validation uses `train=False`: the fixed rewrite only, no randomness."""

    rewrite_inverse_dynamics: bool
    inverse_dynamics_prob: float = 0.0
    modified_ft_prob: float = 0.0
    augment: bool = False
    color_jitter: float = 0.0
    grayscale_prob: float = 0.0
    bbox_shift_px: float = 0.0

    def __call__(self, sample: Sample, rng: np.random.Generator, train: bool = True) -> Sample:
        if self.rewrite_inverse_dynamics:
            sample = inverse_dynamics_sample(sample)
        if not train:
            return sample
        if self.inverse_dynamics_prob > 0.0 and rng.random() < self.inverse_dynamics_prob:
            sample = inverse_dynamics_sample(sample)
        sample = modified_ft(sample, self.modified_ft_prob, rng)
        if self.augment:
            sample = augment_prompt_images(sample, self.color_jitter, self.grayscale_prob, rng)
            sample = shift_bboxes(sample, self.bbox_shift_px, rng)
        return sample
