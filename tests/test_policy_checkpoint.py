"""Checkpoints (safetensors + JSON config) and config (de)serialisation."""

import json

import numpy as np
import pytest
import torch

from midas.policy import PRESETS, ActionTokenizer, Policy, PolicyConfig, PromptTokenizer, collate, count_parameters
from midas.policy.synthetic import synthetic_sample, tiny_config

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def policy_and_batch():
    torch.manual_seed(0)
    policy = Policy(tiny_config()).eval()
    rng = np.random.default_rng(0)
    batch = collate([synthetic_sample(rng) for _ in range(3)], ActionTokenizer(),
                    PromptTokenizer.from_config(policy.config))
    return policy, batch


def _logits(policy, batch):
    with torch.no_grad():
        return [lg.clone() for lg in policy.eval()(batch).logits]


@pytest.mark.parametrize("include_lm", (True, False))
def test_save_load_is_bit_identical(tmp_path, policy_and_batch, include_lm):
    policy, batch = policy_and_batch
    policy.save_pretrained(tmp_path, include_prompt_lm=include_lm)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json", "model.safetensors"]
    loaded = Policy.from_pretrained(tmp_path)
    assert loaded.config == policy.config
    assert all(torch.equal(a, b) for a, b in zip(_logits(policy, batch), _logits(loaded, batch)))
    for k, v in policy.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k]), k


def test_checkpoint_without_lm_is_small(tmp_path, policy_and_batch):
    policy, _ = policy_and_batch
    policy.save_pretrained(tmp_path / "full")
    policy.save_pretrained(tmp_path / "slim", include_prompt_lm=False)
    full, slim = ((tmp_path / d / "model.safetensors").stat().st_size for d in ("full", "slim"))
    assert slim < full / 10


def test_loading_into_a_different_config_names_the_mismatch(tmp_path, policy_and_batch):
    policy, _ = policy_and_batch
    policy.save_pretrained(tmp_path)
    with pytest.raises(ValueError, match=r"stream_pos\.weight: checkpoint \(512, 32\) vs model \(512, 48\)"):
        Policy.from_pretrained(tmp_path, config=tiny_config(embed_dim=48))
    with pytest.raises(ValueError, match=r"missing keys: \['action_mlp"):
        Policy.from_pretrained(tmp_path, config=tiny_config(variant="gato_obj"))


def test_config_json_round_trip_and_unknown_keys(tmp_path):
    cfg = PolicyConfig(variant="vima", embed_dim=64, n_heads=4)
    assert PolicyConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert cfg.residual_connection is False and cfg.autoregressive_actions is False and cfg.cross_attention
    with pytest.raises(ValueError, match="unknown PolicyConfig keys: \\['embd_dim'\\]"):
        PolicyConfig.from_dict({"embd_dim": 3})
    with pytest.raises(ValueError, match="variant"):
        PolicyConfig(variant="gato")


@pytest.mark.parametrize("label", ["4M", "9M", "20M"])
def test_presets_match_their_label(label):
    count = count_parameters(Policy(PRESETS[label], load_lm=False))
    assert abs(count / (float(label[:-1]) * 1e6) - 1) < 0.15, count


@pytest.mark.slow
@pytest.mark.parametrize("label", ["43M", "92M", "200M"])
def test_large_presets_match_their_label(label):
    count = count_parameters(Policy(PRESETS[label], load_lm=False))
    assert abs(count / (float(label[:-1]) * 1e6) - 1) < 0.15, count


def test_2m_preset_is_vimas_config():
    cfg = PRESETS["2M"]
    assert (cfg.embed_dim, cfg.n_layers, cfg.n_heads) == (256, 1, 8)
    assert abs(count_parameters(Policy(cfg, load_lm=False).decoder) / 2.1e6 - 1) < 0.05  # VIMA counts the decoder
