"""benchmarks/twist_probe.py: a T9 episode gives three before/after demonstrations and its angle; the crop probe
learns an angle that only the crops carry, and the box probe cannot."""

from __future__ import annotations

import numpy as np
import torch

import benchmarks.twist_probe as tp


def test_three_demonstrations_before_and_after_with_the_angle() -> None:
    for crops, boxes, angle in tp.episodes(2, "L1"):
        assert crops.shape == (3, 2, 2, 3, 32, 32) and boxes.shape == (3, 2, 2, 4)
        assert 0 <= angle < len(tp.ANGLES)
        assert any(not np.array_equal(crops[k, 0], crops[k, 1]) for k in range(3))  # the turn shows


def _synthetic(n: int, rng: np.random.Generator) -> list:
    """The label is where a bright 8x8 block sits in the after crop (one of 11 spots); crops and boxes are otherwise
    noise, so the boxes say nothing."""
    out = []
    for _ in range(n):
        label = int(rng.integers(len(tp.ANGLES)))
        crops = rng.integers(0, 64, (3, 2, 2, 3, 32, 32), dtype=np.uint8)
        y, x = divmod(label, 4)
        crops[:, 1, :, :, 8 * y : 8 * y + 8, 8 * x : 8 * x + 8] = 255
        out.append((crops, rng.uniform(0, 128, (3, 2, 2, 4)).astype(np.float32), label))
    return out


def test_the_crop_probe_learns_what_only_the_crops_carry() -> None:
    rng = np.random.default_rng(0)
    train, test = _synthetic(256, rng), _synthetic(64, rng)
    torch.manual_seed(0)  # the probes' initial weights
    # 1200 steps: at 600 the result hung on the CPU kernels (AVX2 reached 1.0, AVX-512 0.67; other seeds 0.77)
    assert tp.accuracy(tp.train_probe(tp.CropProbe(), train, steps=1200), test) >= 0.8
    assert tp.accuracy(tp.train_probe(tp.BoxProbe(), train, steps=600), test) <= 0.3


def test_a_frozen_vit_probe_trains_its_head_only() -> None:
    """The checkpoint probe must not change the policy's ViT (it asks what that ViT already holds)."""
    rng = np.random.default_rng(1)
    cfg = tp.preset("2M")
    torch.manual_seed(0)
    vit = tp.CropViT(cfg.vit_width, cfg.vit_layers, cfg.vit_heads, dropout=0.1)
    before = {k: v.clone() for k, v in vit.state_dict().items()}
    probe = tp.CropProbe(vit)
    head = {k: v.clone() for k, v in probe.head.state_dict().items()}
    tp.train_probe(probe, _synthetic(32, rng), steps=5)
    assert all(torch.equal(before[k], v) for k, v in vit.state_dict().items())
    assert any(not torch.equal(head[k], v) for k, v in probe.head.state_dict().items())  # the head learned
    probe.train()
    assert not probe.vit.training and probe.head.training  # no dropout in the frozen ViT while the head trains
