"""The policy's sequence model: causality, autoregressive conditioning, RC, padding, masked mode, overfitting."""

import dataclasses

import numpy as np
import pytest
import torch

from midas.policy import ActionTokenizer, Policy, PromptTokenizer, count_parameters
from midas.policy.collate import collate
from midas.policy.model import PromptObjects
from midas.policy.synthetic import synthetic_sample, tiny_config

torch.set_num_threads(2)
VARIANTS = ("midas", "gato_obj", "vima", "midas_encdec")


@pytest.fixture(scope="module")
def samples():
    rng = np.random.default_rng(0)
    return [synthetic_sample(rng, n_steps=3, n_objects=3)] + [synthetic_sample(rng) for _ in range(3)]


def _batch(samples, cfg):
    return collate(samples, ActionTokenizer(action_dims=cfg.action_dims), PromptTokenizer.from_config(cfg))


def _policy(seed=0, **kw):
    torch.manual_seed(seed)
    return Policy(tiny_config(**kw)).eval()


def _logits(policy, batch, attention="causal"):
    with torch.no_grad():
        return torch.stack([lg for lg in _pad(policy(batch, attention).logits)], dim=2)  # (B, T, D, 100)


def same(a, b):
    """Masked-out tokens contribute exact zeros, so 'unaffected' logits are bit-identical."""
    return torch.equal(a, b)


def differ(a, b):
    return (a - b).abs().max().item() > 1e-7


def _pad(logits):
    return [torch.nn.functional.pad(lg, (0, 100 - lg.shape[-1])) for lg in logits]


@pytest.mark.parametrize("variant", VARIANTS)
def test_later_tokens_do_not_change_earlier_logits(samples, variant):
    policy = _policy(variant=variant)
    batch = _batch(samples, policy.config)
    base = _logits(policy, batch)
    changed = dataclasses.replace(batch, obs_crops=batch.obs_crops.clone(), actions=batch.actions.clone())
    changed.obs_crops[0, 2] = 255 - changed.obs_crops[0, 2]  # last step's observation of sample 0
    changed.actions[0, 1] = (changed.actions[0, 1] + 7) % 50  # step 1's actions
    new = _logits(policy, changed)
    assert same(base[0, :1], new[0, :1])  # step 0 untouched
    assert differ(base[0, 2], new[0, 2])  # step 2 sees both changes
    assert same(base[1:], new[1:])  # other samples untouched
    if policy.config.autoregressive_actions:  # within step 1, dim d sees only dims < d
        assert same(base[0, 1, 0], new[0, 1, 0])
        assert differ(base[0, 1, 1], new[0, 1, 1])


@pytest.mark.parametrize(
    "variant,conditioned", [("midas", True), ("gato_obj", False), ("midas_encdec", True), ("vima", False)]
)
def test_place_distribution_depends_on_decoded_pick(samples, variant, conditioned):
    policy = _policy(variant=variant)
    batch = _batch(samples, policy.config)
    changed = dataclasses.replace(batch, actions=batch.actions.clone())
    changed.actions[:, :, 0] = (changed.actions[:, :, 0] + 25) % 50  # the pick x token
    base, new = _logits(policy, batch), _logits(policy, changed)
    place_x_changed = differ(base[:, 0, 2], new[:, 0, 2])
    assert place_x_changed == conditioned
    assert same(base[:, 0, 0], new[:, 0, 0])  # pick x itself never sees its own token


def test_residual_connection_changes_outputs(samples):
    policy = _policy(residual_connection=True)
    batch = _batch(samples, policy.config)
    with_rc = _logits(policy, batch)
    policy.prompt_encoder.residual = False
    assert differ(with_rc, _logits(policy, batch))
    assert not _policy(variant="gato_obj").prompt_encoder.residual  # baselines default to no RC


def test_outputs_do_not_depend_on_batch_padding(samples):
    policy = _policy()
    together = _logits(policy, _batch(samples, policy.config))
    alone = _logits(policy, _batch(samples[1:2], policy.config))
    t = samples[1].n_steps
    assert torch.allclose(together[1, :t], alone[0, :t], rtol=1e-4, atol=1e-7)


def test_trajectory_losses_are_the_loss_split_by_trajectory(samples):
    """The per-trajectory sums make the batch loss, and a trajectory's sum is its own loss, padding or not: what
    the per-task validation loss relies on."""
    policy = _policy()
    batch = _batch(samples, policy.config)
    with torch.no_grad():
        out = policy(batch)
        sums, counts = out.trajectory_loss, out.trajectory_tokens
        alone = policy(_batch(samples[1:2], policy.config)).loss
    assert counts.tolist() == [s.n_steps * len(out.logits) for s in samples]
    assert torch.allclose(sums.sum() / counts.sum(), out.loss, rtol=1e-6)
    assert torch.allclose(sums[1] / counts[1], alone, rtol=1e-4)
    assert not torch.allclose(sums[0] / counts[0], sums[1] / counts[1])


@pytest.mark.parametrize("variant", ("midas", "midas_encdec"))
def test_masked_mode_sees_future_observations_but_no_future_actions(samples, variant):
    policy = _policy(variant=variant)
    batch = _batch(samples, policy.config)
    base = _logits(policy, batch, "masked")
    future_obs = dataclasses.replace(batch, obs_crops=batch.obs_crops.clone())
    future_obs.obs_crops[0, 2] = 255 - future_obs.obs_crops[0, 2]
    assert differ(base[0, 0], _logits(policy, future_obs, "masked")[0, 0])
    acts = dataclasses.replace(batch, actions=batch.actions.clone())
    acts.actions[0, 1, 2:] = (acts.actions[0, 1, 2:] + 9) % 50  # step 1, dims >= 2, and step 2
    acts.actions[0, 2] = (acts.actions[0, 2] + 9) % 50
    new = _logits(policy, acts, "masked")
    assert same(base[0, :1], new[0, :1])
    assert same(base[0, 1, :3], new[0, 1, :3])
    assert differ(base[0, 1, 3:], new[0, 1, 3:])
    prompt_changed = dataclasses.replace(batch, prompt_crops=255 - batch.prompt_crops)
    assert same(base, _logits(policy, prompt_changed, "masked"))  # prompt is masked


def test_variants_have_equal_decoder_size():
    sizes = {v: count_parameters(_policy(variant=v).decoder) for v in VARIANTS}
    assert len(set(sizes.values())) == 1, sizes


def test_twelve_action_dims(samples):
    policy = _policy(action_dims=12)
    out = policy(_batch(samples, policy.config))
    assert len(out.logits) == 12 and out.accuracy.shape == (12,)


def test_tiny_model_overfits_a_few_trajectories(samples):
    policy = _policy(seed=1)
    batch = _batch(samples, policy.config)
    policy.train()
    opt = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=3e-3)
    for _ in range(150):
        out = policy(batch)
        opt.zero_grad()
        out.loss.backward()
        opt.step()
    policy.eval()
    with torch.no_grad():
        out = policy(batch)
    assert out.loss.item() < 0.05, out.loss.item()
    assert (out.accuracy == 1).all(), out.accuracy


@pytest.mark.parametrize("prompt_encoder,freeze", [("none", "frozen"), ("minilm", "trainable"), ("minilm", "last_k")])
def test_prompt_encoder_options(samples, prompt_encoder, freeze):
    policy = _policy(prompt_encoder=prompt_encoder, lm_freeze=freeze, lm_train_last_k=1)
    policy.train()
    policy(_batch(samples[:2], policy.config)).loss.backward()
    trained = {n.split(".")[0] for n, p in policy.prompt_encoder.lm.named_parameters() if p.grad is not None}
    expected = {"frozen": set(), "trainable": {"embeddings", "encoder"}, "last_k": {"encoder"}}[freeze]
    assert trained == expected
    assert policy.prompt_encoder.lm.training == (freeze != "frozen")


@pytest.mark.parametrize("autocast", [False, True])
def test_object_tokens_carry_the_box_at_init(autocast):
    """Through VIMA's bbox MLP alone a 3-pixel move changes an object token by ~3e-5 of its norm at init (and
    bf16 rounds that away), so the policy never learns where objects are. The fp32 Fourier position path must
    make the box a large part of the token, in bf16 too."""

    def relative_change(bbox_fourier: int) -> float:
        torch.manual_seed(0)
        enc = Policy(tiny_config(bbox_fourier=bbox_fourier), load_lm=False).object_encoder.eval()
        crops = torch.randint(0, 255, (8, 3, 32, 32), dtype=torch.uint8, generator=torch.Generator().manual_seed(1))
        boxes = torch.tensor([[60.0, 40.0, 20.0, 24.0]]).repeat(8, 1)
        views = torch.arange(8) % 2
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
            a = enc(crops, boxes, views).float()
            b = enc(crops, boxes + torch.tensor([3.0, 0.0, 0.0, 0.0]), views).float()
        return float((a - b).norm() / a.norm())

    assert relative_change(6) > 0.05
    assert relative_change(6) > 20 * relative_change(0)


def test_object_activation_switch_builds_its_nonlinearity_and_refuses_others():
    from midas.errors import ConfigError
    from midas.policy.config import OBJECT_ACTIVATIONS
    from midas.policy.object_encoder import ACTIVATIONS

    assert set(OBJECT_ACTIVATIONS) == set(ACTIVATIONS)
    assert tiny_config().object_activation == "relu"  # what every config saved before the switch meant
    for name, cls in ACTIVATIONS.items():
        enc = _policy(object_activation=name).object_encoder
        assert all(isinstance(m[1], cls) for m in [*enc.fusion, *enc.bbox_mlp])
    with pytest.raises(ConfigError, match="object_activation"):
        tiny_config(object_activation="tanh")


def _matching_sample(rng, n_objects=4):
    """The prompt's object is table slot k at step 0 (its target), told only by a solid colour in the
    top-left 16x16 patch: the rest of every crop, the prompt's too, is loud noise drawn anew."""
    s = synthetic_sample(rng, n_steps=1, n_objects=n_objects)
    s.obs_mask[0] = True
    s.obs_crops[0, ..., :16, :16] = rng.integers(0, 256, (n_objects, 1, 3, 1, 1), dtype=np.uint8)
    k = int(rng.integers(0, n_objects))
    dragged = s.prompt_assets["dragged_obj"]
    dragged.objects.crops[0, ..., :16, :16] = s.obs_crops[0, k, ..., :16, :16]
    dragged.objects.mask[0] = True
    dragged.scene_slots = np.array([k])
    return s


def test_matching_off_builds_no_head_and_trains_the_action_loss_alone(samples):
    policy = _policy()
    assert policy.match_head is None and not any("match" in k for k in policy.state_dict())
    out = policy(_batch([_matching_sample(np.random.default_rng(1))], policy.config))
    assert out.match_loss is None and out.objective is out.loss


def test_collate_carries_each_prompt_object_tokens_table_slot():
    s = _matching_sample(np.random.default_rng(2))
    s.prompt_assets["scene"].scene_slots = np.arange(s.prompt_assets["scene"].objects.n_objects)
    b = _batch([s], tiny_config())
    obj = b.prompt_is_obj[0]
    assert (b.prompt_match[0][~obj] == -1).all()
    dragged_k = int(s.prompt_assets["dragged_obj"].scene_slots[0])
    scene_mask = s.prompt_assets["scene"].objects.mask
    # Tokens: the dragged object's (front, top), then the scene's front objects, then its top ones.
    expected = [dragged_k, dragged_k] + [int(i) for v in range(2) for i in np.flatnonzero(scene_mask[:, v])]
    assert b.prompt_match[0][obj].tolist() == expected


def test_matching_loss_teaches_the_tokens_to_find_the_prompt_object_on_the_table():
    torch.manual_seed(0)
    policy = Policy(tiny_config(match_weight=1.0, prompt_encoder="none"))
    cfg = policy.config
    opt = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=3e-3)
    held_out = _batch([_matching_sample(np.random.default_rng(1000 + i)) for i in range(32)], cfg)

    def accuracy():
        policy.eval()
        with torch.no_grad():
            out = policy(held_out)
        policy.train()
        return float(out.match_accuracy)

    before = accuracy()
    for step in range(120):
        batch = _batch([_matching_sample(np.random.default_rng(16 * step + i)) for i in range(16)], cfg)
        out = policy(batch)
        assert torch.isclose(out.objective, out.loss + out.match_loss)
        out.objective.backward()
        opt.step()
        opt.zero_grad()
    assert before < 0.5 and accuracy() > 0.9, (before, accuracy())


def test_matching_reads_the_vit_or_the_fusion_and_refuses_bad_settings():
    from midas.errors import ConfigError

    cfg = tiny_config()
    for features, width in (("vit", cfg.vit_width), ("fusion", cfg.embed_dim)):
        policy = _policy(match_weight=1.0, match_features=features)
        assert policy.match_head.weight.shape == (width, width)
        out = policy(_batch([_matching_sample(np.random.default_rng(4))], policy.config))
        assert out.match_loss is not None and torch.isclose(out.objective, out.loss + out.match_loss)
    with pytest.raises(ConfigError, match="match_weight"):
        tiny_config(match_weight=-1.0)
    with pytest.raises(ConfigError, match="match_features"):
        tiny_config(match_features="token")


def test_matched_context_starts_at_zero_and_marks_the_table_object_that_looks_like_the_prompts():
    s = _matching_sample(np.random.default_rng(5))
    cfg = tiny_config(match_inject=True, match_features="vit")
    torch.manual_seed(0)
    policy = Policy(cfg).eval()
    assert policy.match_head is not None and not policy.match_context.weight.any()
    batch = _batch([s], cfg)
    plain = Policy(tiny_config()).eval()
    plain.load_weights({k: v for k, v in policy.state_dict().items() if "match" not in k})
    assert same(_logits(policy, batch), _logits(plain, batch))  # zero context: the plain policy's outputs

    # Hand-made features: the prompt's one object token (front view) has exactly table slot 2's features. Slot 2
    # then takes (nearly) all of its context at every step; no slot of the other view takes any, nor does a hidden
    # slot.
    torch.nn.init.eye_(policy.match_head.weight)
    width, e = cfg.vit_width, cfg.embed_dim
    table = torch.nn.functional.normalize(torch.randn(1, 1, 4, 2, width), dim=-1).repeat(1, 2, 1, 1, 1)  # B T N V W
    mask = torch.ones(1, 2, 4, 2, dtype=torch.bool)
    mask[0, 1, 3, 0] = False
    context = torch.randn(1, 1, e)
    prompt = PromptObjects(table[:, 0, 2, 0][:, None], context, torch.zeros(1, 1, dtype=torch.long), mask[:, 0, :1, 0])
    with torch.no_grad():
        added = policy._matched_context(table, mask, prompt)  # (B, T, N, V, E)
    for t in range(2):
        share = added[0, t, :, 0] @ context[0, 0] / context.square().sum()  # each slot's share of the context
        assert share[2] > 0.9 and share.sum() == pytest.approx(1.0, abs=1e-5)
    assert not added[0, :, :, 1].any() and not added[0, 1, 3].any()
