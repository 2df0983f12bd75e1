"""Checkpoints (safetensors + JSON config) and config (de)serialisation."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file

from midas.errors import ConfigError, DamagedError
from midas.experiments.release import RELEASE_DIR
from midas.files import CHECKSUMS_NAME, SHA256_KEY, SHA256_RECORD, SKIP_ENV, sha256_file
from midas.files import main as files_main
from midas.policy import PRESETS, ActionTokenizer, Policy, PolicyConfig, PromptTokenizer, count_parameters
from midas.policy.collate import collate
from midas.policy.model import POLICY_FILES, deterministic_safetensors
from midas.policy.synthetic import synthetic_sample, tiny_config

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def policy_and_batch():
    torch.manual_seed(0)
    policy = Policy(tiny_config()).eval()
    rng = np.random.default_rng(0)
    batch = collate(
        [synthetic_sample(rng) for _ in range(3)], ActionTokenizer(), PromptTokenizer.from_config(policy.config)
    )
    return policy, batch


def _logits(policy, batch):
    with torch.no_grad():
        return [lg.clone() for lg in policy.eval()(batch).logits]


@pytest.mark.parametrize("include_lm", (True, False))
def test_save_load_is_bit_identical(tmp_path, policy_and_batch, include_lm):
    policy, batch = policy_and_batch
    policy.save_pretrained(tmp_path, include_prompt_lm=include_lm)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checksums.json", "config.json", "model.safetensors"]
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


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"embed_dim": 50, "n_heads": 8}, "policy.embed_dim must be a multiple of policy.n_heads=8, got 50"),
        ({"n_layers": 0}, "policy.n_layers must be >= 1, got 0"),
        ({"dropout": 1.0}, r"policy.dropout must be in \[0, 1\), got 1.0"),
        ({"action_dims": 7}, "policy.action_dims must be 6 or 12, got 7"),
        ({"variant": "gato"}, "policy.variant must be one of"),
    ],
)
def test_config_errors_name_the_dotted_key_and_are_bad_input(overrides, message):
    with pytest.raises(ConfigError, match=message):
        PolicyConfig(**overrides)


def _training_checkpoint(policy, folder):
    """A policy folder whose only record is a trainer_state.json with the sha256 of its files, as training
    wrote one before every saved policy carried checksums.json."""
    policy.save_pretrained(folder)
    (folder / CHECKSUMS_NAME).unlink()
    sums = {name: sha256_file(folder / name) for name in POLICY_FILES}
    (folder / SHA256_RECORD).write_text(json.dumps({SHA256_KEY: sums}))
    return folder


def _flip_last_byte(path):
    data = bytearray(path.read_bytes())
    data[-1] ^= 0x01
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("name", POLICY_FILES)
def test_loading_a_training_checkpoint_checks_the_recorded_sha256(tmp_path, policy_and_batch, name):
    """A flipped byte in the weights loads fine as far as safetensors knows; the recorded sha256 is what sees it,
    on the evaluation path too (load_checkpoint_policy -> Policy.from_pretrained)."""
    from midas.evaluate.policies import load_checkpoint_policy

    policy, _ = policy_and_batch
    folder = _training_checkpoint(policy, tmp_path / "ckpt")
    assert Policy.from_pretrained(folder).config == policy.config
    _flip_last_byte(folder / name)
    message = f"checkpoint {folder} is damaged: {name} does not match the sha256 recorded when it was saved"
    with pytest.raises(DamagedError, match=message):
        Policy.from_pretrained(folder)
    with pytest.raises(DamagedError, match=message):
        load_checkpoint_policy(str(folder))


def test_a_saved_policy_carries_its_checksums_and_a_flipped_or_cut_file_is_named(tmp_path, policy_and_batch):
    policy, _ = policy_and_batch
    policy.save_pretrained(tmp_path)
    record = json.loads((tmp_path / CHECKSUMS_NAME).read_text())[SHA256_KEY]
    assert record == {name: sha256_file(tmp_path / name) for name in POLICY_FILES}
    weights = tmp_path / "model.safetensors"
    original = weights.read_bytes()
    _flip_last_byte(weights)  # the last byte is weight data: safetensors alone would load it
    with pytest.raises(DamagedError, match=f"{tmp_path} is damaged: model.safetensors does not match the sha256"):
        Policy.from_pretrained(tmp_path)
    Policy.from_pretrained(tmp_path, verify=False)  # what the record is there to catch
    weights.write_bytes(original[:-64])
    with pytest.raises(DamagedError, match=f"checkpoint {tmp_path} is damaged: model.safetensors"):
        Policy.from_pretrained(tmp_path)
    weights.unlink()
    with pytest.raises(DamagedError, match="incomplete: model.safetensors missing"):
        Policy.from_pretrained(tmp_path)


def test_a_folder_without_a_record_is_refused_naming_the_way_out(tmp_path, policy_and_batch, monkeypatch):
    """A folder saved before records existed (or with its record deleted); a trainer_state.json without a
    sha256 (other JSON put in its place) is no record either."""
    policy, _ = policy_and_batch
    policy.save_pretrained(tmp_path)
    (tmp_path / CHECKSUMS_NAME).unlink()
    (tmp_path / SHA256_RECORD).write_text(json.dumps({"progress": {}}))
    with pytest.raises(DamagedError, match=f"has no checksum record .*python -m midas.files record {tmp_path}") as err:
        Policy.from_pretrained(tmp_path)
    assert SKIP_ENV in str(err.value) and "\n" not in str(err.value)
    monkeypatch.setenv(SKIP_ENV, "1")
    Policy.from_pretrained(tmp_path)
    monkeypatch.delenv(SKIP_ENV)
    assert files_main(["record", str(tmp_path)]) == 0
    Policy.from_pretrained(tmp_path)
    _flip_last_byte(tmp_path / "model.safetensors")
    with pytest.raises(DamagedError, match="does not match the sha256"):
        Policy.from_pretrained(tmp_path)


def test_the_released_checkpoint_verifies_and_one_flipped_byte_is_refused(tmp_path):
    released = Path(__file__).parents[1] / RELEASE_DIR
    record = json.loads((released / CHECKSUMS_NAME).read_text())[SHA256_KEY]
    assert record == {name: sha256_file(released / name) for name in POLICY_FILES}
    copy = tmp_path / "rel"
    shutil.copytree(released, copy)
    weights = copy / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0x01
    weights.write_bytes(bytes(data))
    with pytest.raises(DamagedError, match=f"{copy} is damaged: model.safetensors does not match the sha256"):
        Policy.from_pretrained(copy)


def test_non_finite_weights_are_refused(tmp_path, policy_and_batch):
    policy, _ = policy_and_batch
    broken = Policy(policy.config, load_lm=False)
    broken.load_state_dict(policy.state_dict())
    with torch.no_grad():
        broken.action_embed[0].weight[0, 0] = float("nan")
    broken.save_pretrained(tmp_path)
    with pytest.raises(DamagedError, match=r"non-finite weights \(action_embed\.0\.weight\)"):
        Policy.from_pretrained(tmp_path)


_SAVE = """
import sys, torch
from midas.policy.model import Policy
from midas.policy.synthetic import tiny_config
torch.manual_seed(0)
Policy(tiny_config(), load_lm=False).save_pretrained(sys.argv[1], include_prompt_lm=False)
"""


def test_identical_weights_give_identical_bytes_in_two_fresh_processes(tmp_path):
    """safetensors writes its metadata map in a per-process order; save_pretrained sorts it, so a checkpoint's
    bytes (and the evaluation's policy_fingerprint) name its weights, not the process that wrote them. Each file
    must have the sorted header too, which unsorted writing misses in three pairs of processes out of four."""
    for name in ("a", "b"):
        subprocess.run([sys.executable, "-c", _SAVE, str(tmp_path / name)], check=True)
        header = (tmp_path / name / "model.safetensors").read_bytes()[8:200]
        assert header.startswith(b'{"__metadata__":{"format":"midas-policy","include_prompt_lm":"False"}')
    assert sha256_file(tmp_path / "a" / "model.safetensors") == sha256_file(tmp_path / "b" / "model.safetensors")


def test_the_deterministic_writer_reproduces_the_released_file():
    """Re-saving the released weights gives its bytes: the writer's header layout is safetensors' own."""
    released = Path(__file__).parents[1] / RELEASE_DIR / "model.safetensors"
    with safe_open(released, "pt") as f:
        metadata = f.metadata()
    assert deterministic_safetensors(load_file(released), metadata) == released.read_bytes()


def test_a_missing_t5_folder_is_one_config_error():
    """The hub client's OSError (midas never downloads) becomes one line naming the key."""
    with pytest.raises(ConfigError, match="policy.lm_name_or_path '/nonexistent/t5' is not a local language model"):
        Policy(tiny_config(prompt_encoder="t5", lm_name_or_path="/nonexistent/t5"))
