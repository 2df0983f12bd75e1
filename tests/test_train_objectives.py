"""Sample rewrites of the objectives and the paper's tricks, on synthetic Samples (no dataset, no model)."""

from __future__ import annotations

import numpy as np
import pytest

from midas.policy.synthetic import synthetic_sample
from midas.train.config import TrainConfig, apply_overrides
from midas.train.objectives import (
    SampleTransform,
    augment_prompt_images,
    inverse_dynamics_sample,
    modified_ft,
    shift_bboxes,
)


def _sample(seed: int = 0, t: int = 3):
    s = synthetic_sample(np.random.default_rng(seed), n_steps=t)
    s.prompt_assets["dragged_obj"].description = "the red and blue stripe letter V"
    return s


def test_inverse_dynamics_has_t_plus_1_scene_frames_and_same_targets():
    s = _sample(t=3)
    r = inverse_dynamics_sample(s)
    assert r.prompt == "Follow this motion: {frame_0} {frame_1} {frame_2} {frame_3}."
    assert list(r.prompt_assets) == [f"frame_{i}" for i in range(4)]
    for i, a in enumerate(r.prompt_assets.values()):
        assert a.kind == "scene"
        np.testing.assert_array_equal(a.objects.crops, s.obs_crops[i])
        np.testing.assert_array_equal(a.objects.bboxes, s.obs_bboxes[i])
    for k, v in s.actions.items():
        np.testing.assert_array_equal(r.actions[k], v)
    np.testing.assert_array_equal(r.obs_crops, s.obs_crops)


def test_inverse_dynamics_frames_name_the_table_slots():
    sample = inverse_dynamics_sample(synthetic_sample(np.random.default_rng(3), n_steps=2, n_objects=3))
    assert [a.scene_slots.tolist() for a in sample.prompt_assets.values()] == [[0, 1, 2]] * 3


def test_modified_ft_replaces_objects_never_scenes():
    s = _sample()
    always = modified_ft(s, 1.0, np.random.default_rng(0))
    assert "{dragged_obj}" not in always.prompt and "the red and blue stripe letter V" in always.prompt
    assert "{scene}" in always.prompt and "scene" in always.prompt_assets
    assert "dragged_obj" not in always.prompt_assets
    s.prompt_assets["scene"].description = "a scene someone described"  # even then: scenes stay images
    rng = np.random.default_rng(1)
    for _ in range(50):
        out = modified_ft(s, 0.5, rng)
        assert "{scene}" in out.prompt and out.prompt_assets["scene"] is s.prompt_assets["scene"]
    assert modified_ft(s, 0.0, rng) is s
    # pretraining prompts consist of scene frames only: nothing to replace
    r = inverse_dynamics_sample(s)
    assert modified_ft(r, 1.0, rng).prompt == r.prompt


def test_augmentation_touches_prompt_crops_only_and_shift_is_constant():
    s = _sample(t=2)
    a = augment_prompt_images(s, 0.5, 1.0, np.random.default_rng(0))
    np.testing.assert_array_equal(a.obs_crops, s.obs_crops)
    crops = a.prompt_assets["scene"].objects.crops
    assert not np.array_equal(crops, s.prompt_assets["scene"].objects.crops)
    np.testing.assert_array_equal(crops[:, :, 0], crops[:, :, 1])  # grayscale_prob=1: channels equal
    r = inverse_dynamics_sample(s)
    sh = shift_bboxes(r, 8.0, np.random.default_rng(3))
    d = sh.obs_bboxes - r.obs_bboxes
    assert np.allclose(d[..., 2:], 0) and np.abs(d[..., :2]).max() > 0
    assert np.allclose(d, d.reshape(-1, 4)[0], atol=1e-4)  # one shift for every step, object and view
    for name, asset in sh.prompt_assets.items():
        np.testing.assert_allclose(
            asset.objects.bboxes - r.prompt_assets[name].objects.bboxes,
            np.broadcast_to(d.reshape(-1, 4)[0], asset.objects.bboxes.shape),
            atol=1e-4,
        )


def test_transform_validation_mode_is_deterministic_rewrite_only():
    s = _sample()
    t = SampleTransform(
        True, modified_ft_prob=1.0, augment=True, color_jitter=0.5, grayscale_prob=1.0, bbox_shift_px=5.0
    )
    v = t(s, np.random.default_rng(0), train=False)
    np.testing.assert_array_equal(v.obs_bboxes, s.obs_bboxes)
    assert v.prompt.startswith("Follow this motion:")


def test_finetune_inverse_dynamics_share_rewrites_that_share_of_training_samples_only():
    from midas.train.stages import plan_stages

    s = _sample()
    config = TrainConfig.from_dict(apply_overrides({}, ["finetune.inverse_dynamics_prob=0.3"]))
    finetune = plan_stages(config)[-1]
    assert finetune.name == "finetune" and finetune.transform.inverse_dynamics_prob == 0.3
    rewritten = [finetune.transform(s, np.random.default_rng([0, 3, 0, i])).prompt != s.prompt for i in range(400)]
    assert 0.22 < np.mean(rewritten) < 0.38  # a binomial(400, 0.3) share is within this band at > 99.9%
    again = [finetune.transform(s, np.random.default_rng([0, 3, 0, i])).prompt != s.prompt for i in range(400)]
    assert again == rewritten  # the choice is the sample's seeded draw, the same in any worker and after a resume
    assert all(finetune.transform(s, np.random.default_rng(i), train=False).prompt == s.prompt for i in range(50))
    default = plan_stages(TrainConfig())[-1].transform
    assert all(default(s, np.random.default_rng(i)).prompt == s.prompt for i in range(50))
    with pytest.raises(ValueError, match="finetune.inverse_dynamics_prob"):
        TrainConfig.from_dict(apply_overrides({}, ["finetune.inverse_dynamics_prob=1.5"]))


def test_config_overrides_type_checked_and_unknown_keys_listed():
    data = apply_overrides(
        {"policy": "20M"}, ["policy.variant=vima", "optim.lr=3e-4", "data.exclude_tasks=[twist, follow_order]"]
    )
    cfg = TrainConfig.from_dict(data)
    assert cfg.policy.variant == "vima" and cfg.policy.embed_dim == 512 and cfg.policy.residual_connection is False
    assert cfg.optim.lr == 3e-4 and cfg.data.exclude_tasks == ["twist", "follow_order"]
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match=r"valid keys of optim: \['lr'"):
        TrainConfig.from_dict(apply_overrides({}, ["optim.learning_rate=1"]))
    with pytest.raises(ValueError, match="optim.batch_size: expected an integer"):
        TrainConfig.from_dict(apply_overrides({}, ["optim.batch_size=big"]))
    with pytest.raises(ValueError, match="valid keys"):
        TrainConfig.from_dict(apply_overrides({}, ["policy.embed_dims=3"]))
    with pytest.raises(ValueError, match="pretrain.objective"):
        TrainConfig.from_dict(apply_overrides({}, ["pretrain.objective=contrastive"]))


def test_cli_parses_and_loads(tmp_path):
    import argparse

    from midas.train.cli import add_train_commands

    parser = argparse.ArgumentParser()
    add_train_commands(parser.add_subparsers(dest="cmd"))
    args = parser.parse_args(["finetune", "--config", str(tmp_path / "c.yaml"), "--init", "x", "--override", "seed=3"])
    assert args.init == "x" and args.override == ["seed=3"]
