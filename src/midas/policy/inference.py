"""Closed-loop inference: raw env prompt/observations in, env.step-ready actions out, batched over envs.

An adapter only: env dicts become the model's `PromptInputs` / `ObservationInputs` (through the same object
extraction as data generation), `Policy.start` / `Policy.decode_step` do the decoding (prompt encoded once per
episode, then only the new tokens per step with the KV cache), and the bins become actions through each env's
`ActionTokenizer`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from midas.data.objects import ObjectView, extract_objects, extract_prompt_asset
from midas.data.sample import PromptAssetObjects
from midas.policy.actions import ActionTokenizer
from midas.policy.collate import ObservationInputs, pad_objects, pad_prompts, prompt_arrays
from midas.policy.model import DecodeState, Policy
from midas.policy.prompt_tokenizer import PromptTokenizer


def prompt_assets_to_objects(prompt_assets: Mapping[str, Mapping]) -> dict[str, PromptAssetObjects]:
    """env.prompt_assets -> the object-centric form the policy reads (same code as data generation)."""
    return {
        name: PromptAssetObjects(asset.get("placeholder_type", "object"), extract_prompt_asset(asset))
        for name, asset in prompt_assets.items()
    }


def load_policy(checkpoint_dir: str, device: str = "cpu", **runner_kwargs: Any) -> PolicyRunner:
    """A runner around `Policy.from_pretrained(checkpoint_dir)`: what `midas.evaluate` loads for a checkpoint."""
    return PolicyRunner(Policy.from_pretrained(checkpoint_dir).to(device), **runner_kwargs)


class PolicyRunner:
    """Drives a `Policy` over one or several envs in lockstep.

    Usage: `runner.reset_batch([(prompt, prompt_assets, meta_info), ...])`, then
    `runner.act_batch(observations)` once per step (the evaluator's batched-policy contract: an env that has
    finished passes None and gets None back); `reset`/`act` are the single-env forms. `temperature=0` is
    greedy decoding."""

    def __init__(
        self, policy: Policy, temperature: float = 0.0, use_cache: bool = True, generator: torch.Generator | None = None
    ) -> None:
        self.policy = policy
        self.temperature = temperature
        self.use_cache = use_cache
        self.generator = generator
        self.prompt_tokenizer = PromptTokenizer.from_config(policy.config)
        self.device = next(policy.parameters()).device

    # ------------------------------------------------------------------------------------------ episode

    def reset(self, prompt: str, prompt_assets: Mapping[str, Mapping], meta_info: Mapping) -> None:
        self.reset_batch([(prompt, prompt_assets, meta_info)])

    def act(self, obs: Mapping[str, Any]) -> dict[str, np.ndarray]:
        action = self.act_batch([obs])[0]
        assert action is not None
        return action

    def reset_batch(self, contexts: Sequence[tuple[str, Mapping[str, Mapping], Mapping]]) -> None:
        policy, cfg = self.policy, self.policy.config
        prompts, prompt_assets, meta_infos = zip(*contexts)
        policy.eval()
        self.action_tokenizers = [ActionTokenizer.from_meta_info(m, cfg.action_dims) for m in meta_infos]
        self.obj_ids = [[int(k) for k in m["obj_id_to_info"]] for m in meta_infos]
        rows = [
            prompt_arrays(p, prompt_assets_to_objects(a), self.prompt_tokenizer, cfg.max_prompt_tokens)
            for p, a in zip(prompts, prompt_assets)
        ]
        self.state: DecodeState = policy.start(pad_prompts(rows).to(self.device), use_cache=self.use_cache)

    def act_batch(self, observations: Sequence[Mapping[str, Any] | None]) -> list[dict[str, np.ndarray] | None]:
        """One action per env. A finished env (obs None) is fed an empty observation to keep the batch in
        lockstep; its state no longer matters and it gets None."""
        views = [
            ObjectView.empty() if o is None else extract_objects(o["rgb"], o["segm"], ids)
            for o, ids in zip(observations, self.obj_ids)
        ]
        crops, bboxes, mask = pad_objects(
            [v.crops[None] for v in views], [v.bboxes[None] for v in views], [v.mask[None] for v in views]
        )
        ee = torch.tensor([0 if o is None else int(np.asarray(o["ee"]).reshape(-1)[0]) for o in observations])
        obs = ObservationInputs(crops, bboxes, mask, ee).to(self.device)
        bins = self.policy.decode_step(self.state, obs, self.temperature, self.generator)
        self.last_tokens = bins.cpu()  # (B, D) bins of this step, for logging and tests
        return [
            None if o is None else tok.decode(row)
            for o, tok, row in zip(observations, self.action_tokenizers, self.last_tokens)
        ]
