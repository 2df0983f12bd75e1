"""The start scene lever for T5 rearrange_then_restore (`policy.start_inject`): off, nothing is built; on at
initialisation, outputs are the plain policy's (the release's too); decoding with it equals the training forward, with
or without the KV cache, batched or single; and a moved object's tokens learn from it where the object started."""

from pathlib import Path

import numpy as np
import pytest
import torch

from midas.contract import ACTION_KEYS
from midas.data.objects import extract_objects
from midas.data.sample import Sample
from midas.experiments.release import RELEASE_DIR
from midas.policy import ActionTokenizer, Policy, PolicyRunner, PromptTokenizer
from midas.policy.collate import collate
from midas.policy.config import PolicyConfig
from midas.policy.inference import prompt_assets_to_objects
from midas.policy.synthetic import SyntheticEpisode, synthetic_sample, tiny_config

torch.set_num_threads(2)
RELEASE = Path(__file__).resolve().parents[1] / RELEASE_DIR
STEPS = 3


def _batch(samples, cfg):
    return collate(samples, ActionTokenizer(action_dims=cfg.action_dims), PromptTokenizer.from_config(cfg))


def _logits(policy, batch):
    with torch.no_grad():
        out = policy.eval()(batch)
    return torch.cat([lg.flatten() for lg in out.logits])


def _with_start(policy: Policy) -> Policy:
    """The same weights with an (untrained, zero) start context."""
    torch.manual_seed(1)
    started = Policy(PolicyConfig.from_dict({**policy.config.to_dict(), "start_inject": True}), load_lm=False)
    started.load_weights({**policy.state_dict(), "start_context.proj.weight": started.start_context.proj.weight})
    return started.eval()


def test_switch_off_builds_nothing():
    torch.manual_seed(0)
    policy = Policy(tiny_config(prompt_encoder="none"))
    assert policy.start_context is None and not any("start" in k for k in policy.state_dict())
    assert not PolicyConfig().start_inject  # the paper's configuration and the release's
    cfg = tiny_config(start_inject=True)
    assert PolicyConfig.from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize("variant", ("midas", "vima"))
def test_start_inject_starts_as_the_plain_policy_and_then_carries_the_start(variant):
    torch.manual_seed(0)
    plain = Policy(tiny_config(variant=variant, prompt_encoder="none")).eval()
    policy = _with_start(plain)
    assert not policy.start_context.proj.weight.any()
    batch = _batch([synthetic_sample(np.random.default_rng(i), n_steps=3) for i in range(3)], plain.config)
    assert torch.equal(_logits(policy, batch), _logits(plain, batch))  # a zero map: bit-identical outputs
    torch.nn.init.normal_(policy.start_context.proj.weight, 0.0, 0.5)
    assert (_logits(policy, batch) - _logits(plain, batch)).abs().max() > 1e-4
    # Step 0's boxes now reach every later token directly, and still nothing reaches back: step 0's logits do
    # not depend on later observations.
    moved = _batch([synthetic_sample(np.random.default_rng(i), n_steps=3) for i in range(3)], plain.config)
    moved.obs_bboxes[:, 1:] = moved.obs_bboxes[:, 1:].flip(2)
    with torch.no_grad():
        a, b = policy(batch).logits, policy(moved).logits
    assert all(torch.equal(x[:, 0], y[:, 0]) for x, y in zip(a, b))


@pytest.mark.skipif(not (RELEASE / "model.safetensors").is_file(), reason="no released checkpoint")
def test_the_release_with_an_untrained_start_context_decides_as_the_release():
    release = Policy.from_pretrained(RELEASE).eval()
    started = _with_start(release)
    eps, obs = _episodes(3, 2)
    assert _same(_run(PolicyRunner(release), eps, obs), _run(PolicyRunner(started), eps, obs))


def _episodes(seed, n):
    rng = np.random.default_rng(seed)
    eps = [SyntheticEpisode(rng, n_objects=2 + i) for i in range(n)]
    return eps, [[ep.observation() for _ in range(STEPS)] for ep in eps]


def _run(runner, eps, obs, finish_after=None):
    """Greedy decisions per step; `finish_after` {env: steps}: that env passes None after so many steps."""
    runner.reset_batch([(e.prompt, e.prompt_assets, e.meta_info) for e in eps])
    done = finish_after or {}
    return [
        runner.act_batch([None if t >= done.get(i, STEPS) else o[t] for i, o in enumerate(obs)]) for t in range(STEPS)
    ]


def _same(a, b):
    return all(
        (x is None and y is None) or all(np.array_equal(x[k], y[k]) for k in x)
        for sa, sb in zip(a, b)
        for x, y in zip(sa, sb)
    )


def _start_policy(variant="midas"):
    """start_inject with its map drawn large, so that decoding depends on what it adds."""
    torch.manual_seed(0)
    policy = Policy(tiny_config(variant=variant, start_inject=True))
    torch.nn.init.normal_(policy.start_context.proj.weight, 0.0, 0.5)
    return policy.eval()


@pytest.mark.parametrize("variant", ("midas", "vima"))
def test_decoding_with_start_inject_cache_equals_no_cache_and_batched_equals_single(variant):
    """Two envs in lockstep, the one with more objects finishing first (the batch then pads to fewer slots)."""
    policy = _start_policy(variant)
    eps, obs = _episodes(0, 2)
    batched = _run(PolicyRunner(policy, use_cache=True), eps, obs, finish_after={1: 1})
    assert _same(batched, _run(PolicyRunner(policy, use_cache=False), eps, obs, finish_after={1: 1}))
    single = _run(PolicyRunner(policy), eps[:1], obs[:1])
    assert _same([[step[0]] for step in batched], single)
    assert _same([[batched[0][1]]], [_run(PolicyRunner(policy), eps[1:], obs[1:])[0]])


def test_decoding_with_start_inject_equals_the_training_forward():
    """Greedy runner decisions == argmax of the training forward fed with them, and the start context moves the
    logits (the same policy with a zero map gives others)."""
    policy = _start_policy()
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
    batch.actions = torch.stack(tokens)[None, : STEPS - 1]
    with torch.no_grad():
        out = policy(batch)
        forward_choice = torch.stack([lg[0].argmax(-1) for lg in out.logits], dim=-1)
        torch.nn.init.zeros_(policy.start_context.proj.weight)
        plain_logits = torch.cat([lg.flatten() for lg in policy(batch).logits])
    assert torch.equal(forward_choice, batch.actions[0])
    assert (torch.cat([lg.flatten() for lg in out.logits]) - plain_logits).abs().max() > 1e-4


# ----------------------------------------------------------------------------- what the lever is for

N_OBJECTS = 4
COLUMNS = (40.0, 96.0, 152.0, 208.0)  # top-view x of the start places, one object each


def _restore_sample(rng: np.random.Generator) -> Sample:
    """Four objects of one solid colour each start in four columns in random order; at the next step they have
    wandered off and only one is in view. Putting it back (T5's restore, to a start place the prompt never shows)
    needs the column it started in, which only its own step-0 token tells."""
    s = synthetic_sample(rng, n_steps=2, n_objects=N_OBJECTS)
    colours = rng.integers(0, 256, (N_OBJECTS, 3, 1, 1), dtype=np.uint8)
    s.obs_crops = np.broadcast_to(colours[None, :, None], s.obs_crops.shape).copy()
    x = rng.uniform(16, 240, (3, N_OBJECTS))
    x[0] = rng.permutation(COLUMNS)
    s.obs_bboxes[..., 0] = x[..., None]
    s.obs_bboxes[..., 2:] = 12.0
    s.obs_mask[:] = True
    shown = int(rng.integers(N_OBJECTS))
    s.obs_mask[1:] = np.arange(N_OBJECTS)[:, None] == shown
    return s


def _start_column_accuracy(start_inject: bool, steps: int = 40) -> float:
    """Held-out share of moved objects whose start column a linear read of their step-1 observation tokens names,
    after `steps` of training that read with the policy's object embedding. This is what the lever hands on; the
    decoder plays no part, as it would only add the learning of where to look."""
    torch.manual_seed(0)
    policy = Policy(tiny_config(prompt_encoder="none", start_inject=start_inject))
    read = torch.nn.Linear(policy.config.embed_dim, len(COLUMNS))
    params = [p for p in policy.parameters() if p.requires_grad] + list(read.parameters())
    opt = torch.optim.AdamW(params, lr=1e-2)
    cfg = policy.config
    pool = [_batch([_restore_sample(np.random.default_rng(32 * k + i)) for i in range(32)], cfg) for k in range(2)]
    held_out = _batch([_restore_sample(np.random.default_rng(10_000 + i)) for i in range(64)], cfg)

    def logits_and_columns(batch):
        tokens, valid = policy.embed_observations(batch.observations)
        now = (tokens[:, 1] * valid[:, 1, :, None]).sum(1) / valid[:, 1].sum(1, keepdim=True)  # the one in view
        shown = batch.obs_mask[:, 1, :, 0].float().argmax(1)
        start_x = batch.obs_bboxes[torch.arange(batch.size), 0, shown, 0, 0]
        return read(now), (start_x[:, None] == torch.tensor(COLUMNS)).float().argmax(1)

    for step in range(steps):
        torch.nn.functional.cross_entropy(*logits_and_columns(pool[step % 2])).backward()
        opt.step()
        opt.zero_grad()
    policy.eval()
    with torch.no_grad():
        logits, columns = logits_and_columns(held_out)
    return float((logits.argmax(1) == columns).float().mean())


def test_start_context_hands_a_moved_object_its_start_place():
    """With the lever the moved object's current tokens name the column it started in; without it they cannot
    (chance is 1 in 4: where an object is now says nothing of where it started)."""
    on, off = _start_column_accuracy(True), _start_column_accuracy(False)
    assert on > 0.9 and off < 0.5, (on, off)
