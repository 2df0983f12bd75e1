"""benchmarks/dead_units.py sees a dead fusion MLP: killing its hidden units (a large negative bias, as training
left the ReLU policies) drops them to 0 alive and the tokens' appearance share to exactly 0, while a fresh policy has
live units and tokens that move with the crop."""

from __future__ import annotations

import numpy as np
import torch

import benchmarks.dead_units as du
from midas.policy import Policy
from midas.policy.synthetic import synthetic_sample, tiny_config


def test_a_killed_fusion_reads_as_dead_and_appearance_blind() -> None:
    rng = np.random.default_rng(0)
    samples = [synthetic_sample(rng, n_steps=2, n_objects=4) for _ in range(4)]
    torch.manual_seed(0)
    policy = Policy(tiny_config(prompt_encoder="none")).eval()
    fresh = du.alive_units(policy, samples)
    assert all(fresh[f"object_encoder.fusion.{v}.1"][0] > 0 for v in (0, 1))
    assert du.appearance_share(policy, samples) > 1e-4  # small at init: the position path dominates a new token
    with torch.no_grad():
        for fusion in policy.object_encoder.fusion:
            fusion[0].bias.fill_(-1e3)
    dead = du.alive_units(policy, samples)
    assert all(dead[f"object_encoder.fusion.{v}.1"][0] == 0 for v in (0, 1))
    assert dead["object_encoder.bbox_mlp.0.1"] == fresh["object_encoder.bbox_mlp.0.1"]  # the other MLPs unchanged
    assert du.appearance_share(policy, samples) == 0.0
