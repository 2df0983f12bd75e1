"""The turn lever for T9 twist: turn targets from the stored data, the turn head's loss (`policy.turn_weight`) and the
turn handed to the after-pictures' tokens (`policy.turn_inject`): off, nothing changes; injected at init, nothing
changes; decoding with it equals the training forward; and the head learns a turn from synthetic pictures."""

import dataclasses
import sys

import numpy as np
import pytest
import torch

import benchmarks.turn_accuracy as turn_accuracy
from benchmarks.turn_accuracy import with_turn_head
from midas.contract import ACTION_KEYS
from midas.data.objects import TURN_CLASSES, TURN_STEP_DEG, ObjectView, extract_objects, turn_classes, turn_partner
from midas.data.sample import PromptAssetObjects, Sample
from midas.errors import ConfigError
from midas.policy import ActionTokenizer, Policy, PolicyRunner, PromptTokenizer
from midas.policy.collate import collate
from midas.policy.config import TURN_FEATURES
from midas.policy.inference import prompt_assets_to_objects
from midas.policy.synthetic import SyntheticEpisode, synthetic_sample, tiny_config

torch.set_num_threads(2)
PROMPT = "From {before_twist_1} to {after_twist_1}. From {before_twist_2} to {after_twist_2}. Now twist {dragged_obj}."
STEPS = 3


def _ray(yaw: float, size: int = 32) -> np.ndarray:
    """uint8 (3, size, size): a bar from the centre towards `yaw` (counter-clockwise, radians) with a spot at its tip,
    on black. No rotational symmetry, so each turn of it is a different picture."""
    y, x = np.mgrid[:size, :size] - (size - 1) / 2
    along = x * np.cos(yaw) - y * np.sin(yaw)
    across = x * np.sin(yaw) + y * np.cos(yaw)
    bar = (np.abs(across) < 2.0) & (along > 0) & (along < 14)
    tip = (along - 11) ** 2 + across**2 < 9
    img = np.zeros((3, size, size), np.uint8)
    img[0][bar] = 255
    img[1][tip] = 255
    return img


def _picture(yaw: float) -> ObjectView:
    """One object, seen in both views as `_ray(yaw)`."""
    crop = _ray(yaw)
    return ObjectView(np.stack([crop, crop])[None], np.full((1, 2, 4), 16.0, np.float32), np.ones((1, 2), bool))


def _twist_sample(rng: np.random.Generator, starts: int = 0):
    """A synthetic trajectory with two before/after pairs of ray pictures turned by a random number of classes, each
    pair from its own start yaw: a random one, or one of `starts` evenly spaced ones (the after-picture alone then
    does not tell the turn); the after-pictures carry the turn target."""
    turn = int(rng.integers(TURN_CLASSES))
    s = synthetic_sample(rng, n_steps=2, n_objects=3, prompt=PROMPT)
    target = np.zeros((1, TURN_CLASSES), bool)
    target[0, turn] = True
    for k in (1, 2):
        theta = float(rng.integers(starts) * 2 * np.pi / starts if starts else rng.uniform(0, 2 * np.pi))
        after = theta + np.deg2rad(TURN_STEP_DEG * turn)
        s.prompt_assets[f"before_twist_{k}"] = PromptAssetObjects("scene", _picture(theta))
        s.prompt_assets[f"after_twist_{k}"] = PromptAssetObjects("scene", _picture(after), turn=target)
    return s, turn


def _batch(samples, cfg):
    return collate(samples, ActionTokenizer(action_dims=cfg.action_dims), PromptTokenizer.from_config(cfg))


def _logits(policy, batch):
    with torch.no_grad():
        out = policy.eval()(batch)
    return torch.cat([lg.flatten() for lg in out.logits])


def test_turn_classes_follow_the_shapes_symmetry_and_refuse_off_grid_turns():
    step = np.deg2rad(TURN_STEP_DEG)
    assert np.flatnonzero(turn_classes(-3 * step, 2 * np.pi)).tolist() == [9]  # twist by 90 degrees: yaw - 90
    assert np.flatnonzero(turn_classes(2 * step + 2 * np.pi, 2 * np.pi)).tolist() == [2]  # q and -q: 2π apart
    assert np.flatnonzero(turn_classes(step, np.pi)).tolist() == [1, 7]  # a cross turned by 30 or by 210
    assert np.flatnonzero(turn_classes(step, np.pi / 4)).tolist() == [1, 4, 7, 10]  # a block: every 45 degrees
    assert not turn_classes(step / 2, 2 * np.pi).any()  # between two classes: no target
    assert not turn_classes(step, None).any() and not turn_classes(step, 0.0).any()  # round / ring: no target
    assert turn_partner("after_twist_3") == "before_twist_3" and turn_partner("before_twist_3") is None


def test_collate_pairs_each_after_token_with_its_before_token_in_the_same_view():
    s, turn = _twist_sample(np.random.default_rng(0))
    s.prompt_assets["before_twist_2"].objects.mask[0, 1] = False  # the second pair's before-picture: no top view
    b = _batch([s], tiny_config())
    pair, views, is_obj = b.prompt_pair[0], b.prompt_views[0], b.prompt_is_obj[0]
    paired = (pair >= 0).nonzero().flatten()
    assert len(paired) == 3  # pair 1 in both views, pair 2 in the front view only
    for token in paired:
        assert is_obj[pair[token]] and views[pair[token]] == views[token] and pair[token] < token
        assert b.prompt_turn[0, token].nonzero().flatten().tolist() == [turn]
    assert not b.prompt_turn[0][pair < 0].any()
    assert b.prompt.pair is b.prompt_pair


def test_switches_off_build_nothing_and_ignore_the_pairs():
    """Off (the default, the paper's configuration and the release): no turn weights, no turn output, the same
    objective object as the action loss, and outputs that do not depend on the pairs or their targets."""
    torch.manual_seed(0)
    policy = Policy(tiny_config(prompt_encoder="none"))
    assert policy.turn_head is None and policy.turn_context is None
    assert not any("turn" in k for k in policy.state_dict())
    batch = _batch([_twist_sample(np.random.default_rng(i))[0] for i in range(3)], policy.config)
    out = policy(batch)
    assert out.turn_loss is None and out.objective is out.loss
    unpaired = dataclasses.replace(batch, prompt_pair=torch.full_like(batch.prompt_pair, -1))
    assert torch.equal(_logits(policy, batch), _logits(policy, unpaired))
    with pytest.raises(ConfigError, match="turn_weight"):
        tiny_config(turn_weight=-1.0)


@pytest.mark.parametrize("variant,features", [("midas", "match"), ("vima", "match"), ("midas", "own")])
def test_turn_inject_starts_as_the_plain_policy(variant, features):
    torch.manual_seed(0)
    policy = Policy(
        tiny_config(variant=variant, prompt_encoder="none", turn_inject=True, turn_weight=1.0, turn_features=features)
    )
    assert not policy.turn_context.weight.any()
    plain = Policy(tiny_config(variant=variant, prompt_encoder="none"))
    plain.load_weights({k: v for k, v in policy.state_dict().items() if not k.startswith("turn_")})
    batch = _batch([_twist_sample(np.random.default_rng(i))[0] for i in range(3)], policy.config)
    assert torch.equal(_logits(policy, batch), _logits(plain, batch))  # zero context: bit-identical outputs
    out = policy(batch)
    assert out.turn_loss is not None and torch.isclose(out.objective, out.loss + out.turn_loss)
    torch.nn.init.normal_(policy.turn_context.weight, 0.0, 0.5)  # once it has learned something, it matters
    assert (_logits(policy, batch) - _logits(plain, batch)).abs().max() > 1e-4


class _TwistEpisode(SyntheticEpisode):
    """SyntheticEpisode whose prompt has two before/after scene pictures of one object besides its own assets."""

    def __init__(self, rng: np.random.Generator, n_objects: int = 3) -> None:
        super().__init__(rng, n_objects)
        self.prompt = PROMPT
        base = self.prompt_assets["scene"]
        for name in ("before_twist_1", "after_twist_1", "before_twist_2", "after_twist_2"):
            segm = {v: np.where(base["segm"][v] == self.obj_ids[0], 2, 0).astype(np.uint8) for v in ("front", "top")}
            segm["obj_info"] = [{"obj_id": 2, "obj_name": "letter R", "obj_color": "red"}]
            rgb = {v: rng.integers(0, 256, a.shape, dtype=np.uint8) for v, a in base["rgb"].items()}
            self.prompt_assets[name] = {"rgb": rgb, "segm": segm, "placeholder_type": "scene"}


def _inject_policy(variant="midas"):
    """turn_inject with its context map drawn large, so that decoding depends on what it adds."""
    torch.manual_seed(0)
    policy = Policy(tiny_config(variant=variant, turn_inject=True))
    torch.nn.init.normal_(policy.turn_context.weight, 0.0, 0.5)
    return policy.eval()


def _run(runner, eps, obs):
    runner.reset_batch([(e.prompt, e.prompt_assets, e.meta_info) for e in eps])
    return [runner.act_batch([o[t] for o in obs]) for t in range(STEPS)]


def _episodes(seed, n):
    rng = np.random.default_rng(seed)
    eps = [_TwistEpisode(rng, n_objects=2 + i) for i in range(n)]
    return eps, [[ep.observation() for _ in range(STEPS)] for ep in eps]


def _same(a, b):
    return all(np.array_equal(x[k], y[k]) for sa, sb in zip(a, b) for x, y in zip(sa, sb) for k in x)


@pytest.mark.parametrize("variant", ("midas", "vima"))
def test_decoding_with_turn_inject_cache_equals_no_cache_and_batched_equals_single(variant):
    policy = _inject_policy(variant)
    eps, obs = _episodes(0, 2)
    batched = _run(PolicyRunner(policy, use_cache=True), eps, obs)
    assert _same(batched, _run(PolicyRunner(policy, use_cache=False), eps, obs))
    for i in range(2):
        single = _run(PolicyRunner(policy), eps[i : i + 1], obs[i : i + 1])
        assert _same([[step[i]] for step in batched], single)


def test_decoding_with_turn_inject_equals_the_training_forward():
    """Greedy runner decisions == argmax of the training forward fed with them, and the injected turn moves them
    (the same policy with a zero context decides otherwise somewhere)."""
    policy = _inject_policy()
    eps, obs = _episodes(2, 1)
    ep, ob = eps[0], obs[0]
    runner = PolicyRunner(policy)
    runner.reset(ep.prompt, ep.prompt_assets, ep.meta_info)
    tokens = []
    for o in ob:
        runner.act(o)
        tokens.append(runner.last_tokens[0])
    views = [extract_objects(o["rgb"], o["segm"], ep.obj_ids) for o in ob]
    sample = Sample(
        task="synthetic",
        prompt=ep.prompt,
        prompt_assets=prompt_assets_to_objects(ep.prompt_assets),
        obs_crops=np.stack([v.crops for v in views]),
        obs_bboxes=np.stack([v.bboxes for v in views]),
        obs_mask=np.stack([v.mask for v in views]),
        ee=0,
        actions={k: np.zeros((STEPS - 1, 2 if "position" in k else 4), np.float32) for k in ACTION_KEYS},
    )
    batch = _batch([sample], policy.config)
    assert (batch.prompt_pair >= 0).sum() >= 2  # the pairs reach the policy
    batch.actions = torch.stack(tokens)[None, : STEPS - 1]
    with torch.no_grad():
        out = policy(batch)
        forward_choice = torch.stack([lg[0].argmax(-1) for lg in out.logits], dim=-1)
        torch.nn.init.zeros_(policy.turn_context.weight)
        plain_logits = torch.cat([lg.flatten() for lg in policy(batch).logits])
    assert torch.equal(forward_choice, batch.actions[0])
    assert (torch.cat([lg.flatten() for lg in out.logits]) - plain_logits).abs().max() > 1e-4


@pytest.mark.parametrize("features", TURN_FEATURES)
def test_turn_head_learns_a_synthetic_turn(features):
    """On ray pictures turned by one of 12 angles from one of two opposite starts, the head's held-out accuracy goes
    from about chance (1 in 12) to far above it in 100 steps of the turn loss alone (the decoder plays no part in
    it, so only the prompt is embedded), reading the shared crop ViT's features or its own crop ViT's."""
    torch.manual_seed(0)
    policy = Policy(tiny_config(prompt_encoder="none", turn_weight=1.0, turn_features=features))
    cfg = policy.config
    opt = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-2)
    pool = [
        _batch([_twist_sample(np.random.default_rng(32 * k + i), starts=2)[0] for i in range(32)], cfg) for k in (0, 1)
    ]
    held_out = _batch([_twist_sample(np.random.default_rng(10_000 + i), starts=2)[0] for i in range(32)], cfg)

    def turn(batch):
        return policy._turn_loss(policy._embed_prompt(batch.prompt, match=False)[2], batch)

    def accuracy():
        policy.eval()
        with torch.no_grad():
            acc = float(turn(held_out)[1])
        policy.train()
        return acc

    before = accuracy()
    for step in range(100):
        turn(pool[step % 2])[0].backward()
        opt.step()
        opt.zero_grad()
    after = accuracy()
    assert before < 0.2 and after > 0.35, (before, after)


def test_an_own_turn_vit_leaves_the_shared_object_encoder_to_the_other_losses():
    """Under turn_features="own" the turn loss trains the turn's own crop ViT and head only: none of its gradient
    reaches the shared object encoder (whose features serve the actions and the matching), and the head reads the
    own ViT's features (changing the shared ViT leaves the turn logits as they were)."""
    torch.manual_seed(0)
    policy = Policy(tiny_config(prompt_encoder="none", turn_weight=1.0, turn_features="own", match_weight=1.0))
    batch = _batch([_twist_sample(np.random.default_rng(i))[0] for i in range(4)], policy.config)
    turn = policy._turn_loss(policy._embed_prompt(batch.prompt, match=False)[2], batch)[0]
    turn.backward()
    assert all(p.grad is None or not p.grad.any() for p in policy.object_encoder.parameters())
    assert all(p.grad is not None and p.grad.any() for p in policy.turn_vit.parameters() if p.requires_grad)
    with torch.no_grad():
        before = policy._embed_prompt(batch.prompt, match=False)[2]
        for p in policy.object_encoder.vit.parameters():
            p.add_(torch.randn_like(p))
        assert torch.equal(before, policy._embed_prompt(batch.prompt, match=False)[2])
    with pytest.raises(ConfigError, match="turn_features"):
        tiny_config(turn_features="vit")


def test_reader_names_twists_angle_from_the_stored_trajectory_only_when_asked(tmp_path, capsys, monkeypatch):
    """Real T9 episodes, written and read back: each after-picture's turn target is the episode's unstated angle
    (clockwise, so the class of -A), read only with turns=True; the pairs' tokens carry it through collate."""
    from midas.bench import make_env
    from midas.bench.tasks.twist import N_DEMOS
    from midas.data.generate import run_episode
    from midas.data.manifest import Manifest, write_manifest
    from midas.data.reader import TrajectoryDataset
    from midas.data.writer import ShardWriter

    env = make_env("twist", "L1")
    angles, writer = [], ShardWriter(tmp_path / "shard-000-00000.h5", 4)
    try:
        for seed in range(2):
            ep = run_episode(env, "twist", "train", seed)
            assert ep is not None
            writer.add(ep)
            angles.append(env.unwrapped.task.angle)
    finally:
        env.close()
    manifest = Manifest(origin={"kind": "test"})
    manifest.shards.append(writer.close())
    write_manifest(str(tmp_path), manifest)

    assert all(a.turn is None for a in TrajectoryDataset(tmp_path)[0].prompt_assets.values())  # not read unless asked
    data = TrajectoryDataset(tmp_path, turns=True)
    for i, angle in enumerate(angles):
        sample = data[i]
        assert sample.prompt_assets["before_twist_1"].turn is None
        expected = (-angle // TURN_STEP_DEG) % TURN_CLASSES
        for k in range(1, N_DEMOS + 1):
            assert np.flatnonzero(sample.prompt_assets[f"after_twist_{k}"].turn[0]).tolist() == [expected]
        b = _batch([sample], tiny_config())
        assert (b.prompt_turn[0][b.prompt_pair[0] >= 0].float().argmax(-1) == expected).all()

    # benchmarks/turn_accuracy.py reads the same targets: a head that always names the first episode's class is
    # right on that episode's 3 pairs x 2 views, and per prompt, only there (the two angles differ).
    assert angles[0] != angles[1]
    torch.manual_seed(0)
    policy = Policy(tiny_config(prompt_encoder="none", turn_weight=1.0))
    with torch.no_grad():
        policy.turn_head[2].weight.zero_()
        policy.turn_head[2].bias.copy_(torch.arange(TURN_CLASSES) == (-angles[0] // TURN_STEP_DEG) % TURN_CLASSES)
    policy.save_pretrained(tmp_path / "policy", include_prompt_lm=False)
    monkeypatch.setattr(sys, "argv", ["turn_accuracy.py", str(tmp_path / "policy"), str(tmp_path), "--split", "all"])
    turn_accuracy.main()
    out = capsys.readouterr().out
    assert "| per paired token (12) | 50% |" in out and "| per prompt, mean logits (2) | 50% |" in out

    # --train gives a headless policy a fresh head (own ViT here) and trains the turn's modules only; --save keeps it.
    plain = Policy(tiny_config(prompt_encoder="none"))
    plain.save_pretrained(tmp_path / "plain", include_prompt_lm=False)
    argv = ["turn_accuracy.py", str(tmp_path / "plain"), str(tmp_path), "--split", "all", "--train", "3"]
    argv += ["--train-batch", "2", "--features", "own", "--save", str(tmp_path / "turned")]
    monkeypatch.setattr(sys, "argv", argv)
    turn_accuracy.main()
    assert "step 3: turn loss" in capsys.readouterr().out
    turned = Policy.from_pretrained(tmp_path / "turned")
    assert turned.config.turn_features == "own" and turned.turn_vit is not None
    assert turned.config.turn_inject and not turned.turn_context.weight.any()  # a fine-tuning init, inert until trained
    before, after = plain.state_dict(), turned.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # every weight but the turn's is the checkpoint's
    fresh = with_turn_head(plain, "own").state_dict()
    assert any(not torch.equal(fresh[k], after[k]) for k in after if k.startswith("turn_head."))  # the head learnt
