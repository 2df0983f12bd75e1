"""Closed-loop runner: KV cache == no cache, batched == single env, and the runner reproduces the
teacher-forced training forward on its own decisions."""

import numpy as np
import pytest
import torch

from midas.data.objects import extract_objects
from midas.data.sample import Sample
from midas.policy import ActionTokenizer, Policy, PolicyRunner, PromptTokenizer
from midas.policy.collate import collate
from midas.policy.inference import load_policy, prompt_assets_to_objects
from midas.policy.synthetic import SyntheticEpisode, tiny_config

torch.set_num_threads(2)
VARIANTS = ("midas", "gato_obj", "vima", "midas_encdec")
STEPS = 4


def _policy(variant, inject=False):
    """`inject`: with match_inject, its context map drawn large, so that decoding depends on what it adds."""
    torch.manual_seed(0)
    policy = Policy(tiny_config(variant=variant, match_inject=inject))
    if inject:
        torch.nn.init.normal_(policy.match_context.weight, 0.0, 0.5)
    return policy


def _episodes(seed, n):
    rng = np.random.default_rng(seed)
    eps = [SyntheticEpisode(rng, n_objects=2 + i) for i in range(n)]
    return eps, [[ep.observation() for _ in range(STEPS)] for ep in eps]


def _run(runner, eps, obs):
    runner.reset_batch([(e.prompt, e.prompt_assets, e.meta_info) for e in eps])
    return [runner.act_batch([o[t] for o in obs]) for t in range(STEPS)]


def _same_actions(a, b):
    return all(np.array_equal(x[k], y[k]) for sa, sb in zip(a, b) for x, y in zip(sa, sb) for k in x)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("inject", (False, True))
def test_cache_gives_the_same_actions(variant, inject):
    policy = _policy(variant, inject)
    eps, obs = _episodes(0, 2)
    cached = _run(PolicyRunner(policy, use_cache=True), eps, obs)
    uncached = _run(PolicyRunner(policy, use_cache=False), eps, obs)
    assert _same_actions(cached, uncached)


@pytest.mark.parametrize("inject", (False, True))
def test_batched_envs_match_single_envs(inject):
    policy = _policy("midas", inject)
    eps, obs = _episodes(1, 2)
    batched = _run(PolicyRunner(policy), eps, obs)
    for i in range(2):
        single = _run(PolicyRunner(policy), eps[i : i + 1], obs[i : i + 1])
        assert _same_actions([[step[i]] for step in batched], single)


@pytest.mark.parametrize(("variant", "inject"), (("midas", False), ("vima", False), ("midas", True)))
def test_runner_matches_teacher_forced_forward(variant, inject):
    """Greedy runner decisions == argmax of the training forward fed with those decisions: decoding reads each
    dimension where training taught it (the sequence is built by shared helpers, the read positions are not)."""
    policy = _policy(variant, inject)
    eps, obs = _episodes(2, 1)
    ep, ob = eps[0], obs[0]
    tokens = []
    runner = PolicyRunner(policy)
    runner.reset(ep.prompt, ep.prompt_assets, ep.meta_info)
    tok = ActionTokenizer.from_meta_info(ep.meta_info)
    for o in ob:
        action = runner.act(o)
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
        actions={k: np.zeros((STEPS - 1, 4), np.float32) for k in action},
    )
    batch = collate([sample], tok, PromptTokenizer.from_config(policy.config))
    batch.actions = torch.stack(tokens)[None, : STEPS - 1]
    with torch.no_grad():
        out = policy.eval()(batch)
    forward_choice = torch.stack([lg[0].argmax(-1) for lg in out.logits], dim=-1)
    assert torch.equal(forward_choice, batch.actions[0])


def test_temperature_sampling_is_seeded_and_in_bounds():
    policy = _policy("midas")
    eps, obs = _episodes(3, 1)
    runs = [
        _run(PolicyRunner(policy, temperature=1.0, generator=torch.Generator().manual_seed(7)), eps, obs)
        for _ in range(2)
    ]
    assert _same_actions(*runs)
    for step in runs[0]:
        pos = step[0]["pose1_position"]
        assert 0.25 <= pos[0] <= 0.75 and -0.5 <= pos[1] <= 0.5


def test_finished_envs_pass_none_and_load_policy(tmp_path):
    policy = _policy("midas")
    policy.save_pretrained(tmp_path, include_prompt_lm=False)
    runner = load_policy(str(tmp_path))
    eps, obs = _episodes(4, 2)
    runner.reset_batch([(e.prompt, e.prompt_assets, e.meta_info) for e in eps])
    first = runner.act_batch([obs[0][0], obs[1][0]])
    second = runner.act_batch([None, obs[1][1]])
    assert first[0] is not None and second[0] is None and second[1]["pose1_rotation"].shape == (4,)


def _hide(observation, obj_id, view):
    """The observation with one object removed from one view's segmentation (as if occluded there)."""
    segm = dict(observation["segm"])
    segm[view] = np.where(segm[view] == obj_id, 0, segm[view]).astype(segm[view].dtype)
    return {**observation, "segm": segm}


def test_single_env_drops_invisible_objects_like_the_batched_mask():
    """A single env feeds only its visible object tokens; a batch masks the invisible ones. Same actions, with
    and without the cache."""
    policy = _policy("midas")
    eps, obs = _episodes(5, 2)
    obs[0] = [_hide(o, eps[0].obj_ids[t % 2], ("front", "top")[t % 2]) for t, o in enumerate(obs[0])]
    batched = _run(PolicyRunner(policy), eps, obs)
    for use_cache in (True, False):
        single = _run(PolicyRunner(policy, use_cache=use_cache), eps[:1], obs[:1])
        assert _same_actions([[step[0]] for step in batched], single)


def test_cache_grows_past_its_first_allocation():
    """The preallocated key/value buffer starts at 64 slots; a longer episode must grow it without changing
    any action."""
    policy = _policy("midas")
    rng = np.random.default_rng(6)
    ep = SyntheticEpisode(rng, n_objects=4)
    observations = [ep.observation() for _ in range(8)]
    actions = {}
    for use_cache in (True, False):
        runner = PolicyRunner(policy, use_cache=use_cache)
        runner.reset(ep.prompt, ep.prompt_assets, ep.meta_info)
        actions[use_cache] = [[runner.act(o)] for o in observations]
        if use_cache:
            assert runner.state.cache[0]["length"] > 64
    assert _same_actions(actions[True], actions[False])
