"""benchmarks/prompt_match.py: each T17 episode has five candidate containers (the start one left out) and the target
among them; a scene whose target crop *is* the prompt crop is matched every time, by any feature; the trained probe
learns a matching that neither raw pixels nor an untrained encoder find."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch

import benchmarks.prompt_match as pm
from midas.policy.object_encoder import CropViT


def test_five_candidates_and_an_exact_copy_of_the_prompt_is_always_the_nearest() -> None:
    data = pm.episodes(2, "L1")
    assert all(scene.n_objects == 5 and 0 <= target < 5 for scene, _, target in data)
    for scene, prompt, target in data:
        scene.crops[target] = prompt.crops[0]
    assert pm.hit_rate(data, lambda c: c.float().flatten(1)) == [1.0, 1.0]


def _quadrant(n: int, rng: np.random.Generator) -> list:
    """The target is told only by a faint solid colour in its top-left 16x16 patch; the other three patches are loud
    noise, drawn anew for every crop (the prompt's too), so raw pixel distance is mostly noise."""
    out = []
    for _ in range(n):
        crops = rng.integers(0, 256, (6, 2, 3, 32, 32), dtype=np.uint8)
        crops[..., :16, :16] = rng.integers(96, 160, (6, 1, 3, 1, 1), dtype=np.uint8)
        target = int(rng.integers(5))
        crops[5, :, :, :16, :16] = crops[target, :, :, :16, :16]
        out.append((SimpleNamespace(crops=crops[:5]), SimpleNamespace(crops=crops[5:]), target))
    return out


def test_the_trained_probe_learns_a_matching_that_raw_pixels_miss() -> None:
    rng = np.random.default_rng(0)
    train, test = _quadrant(300, rng), _quadrant(60, rng)
    assert max(pm.hit_rate(test, lambda c: c.float().flatten(1))) < 0.5
    assert max(pm.probe_rates(train, test, steps=0)) < 0.4  # untrained: as lost as the pixels
    assert min(pm.probe_rates(train, test, steps=300)) >= 0.8


def test_the_linear_probe_trains_its_map_and_leaves_the_checkpoints_vit_as_it_was() -> None:
    rng = np.random.default_rng(1)
    torch.manual_seed(0)
    vit = CropViT(16, 1, 2, dropout=0.0)
    before = {k: v.clone() for k, v in vit.state_dict().items()}
    probe = pm.trained_probe(_quadrant(64, rng), view=0, steps=20, frozen=vit)
    assert all(torch.equal(before[k], v) for k, v in vit.state_dict().items())
    assert not torch.equal(probe[1].weight, torch.eye(16))  # the map did train
