"""Closed-loop inference: raw env prompt/observations in, env.step-ready actions out, batched over envs.

The prompt is encoded once per episode. Each `act` appends only the new tokens (the previous step's last
action token and the current observation tokens, then one token per decoded action dimension) and, with the
KV cache, attends over cached keys/values, so step t costs O(new tokens) instead of re-running the history.
Without the cache the same token chunks are re-run from scratch every call; both paths build identical
sequences, which the tests check."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
import torch

from midas.data.objects import ObjectView, extract_objects, extract_prompt_asset
from midas.data.sample import PromptAssetObjects
from midas.policy.actions import ActionTokenizer
from midas.policy.collate import pad_objects, pad_prompts, prompt_arrays
from midas.policy.model import Policy, causal_mask
from midas.policy.prompt_encoder import PromptTokenizer


def prompt_assets_to_objects(prompt_assets: Mapping[str, Mapping]) -> dict[str, PromptAssetObjects]:
    """env.prompt_assets -> the object-centric form the policy reads (same code as data generation)."""
    return {name: PromptAssetObjects(asset.get("placeholder_type", "object"), extract_prompt_asset(asset))
            for name, asset in prompt_assets.items()}


def load_policy(checkpoint_dir: str, device: str = "cpu", **runner_kwargs: Any) -> "PolicyRunner":
    """A runner around `Policy.from_pretrained(checkpoint_dir)`: what `midas.evaluate` loads for a checkpoint."""
    return PolicyRunner(Policy.from_pretrained(checkpoint_dir).to(device), **runner_kwargs)


class PolicyRunner:
    """Drives a `Policy` over one or several envs in lockstep.

    Usage: `runner.reset_batch([(prompt, prompt_assets, meta_info), ...])`, then
    `runner.act_batch(observations)` once per step (the evaluator's batched-policy contract: an env that has
    finished passes None and gets None back); `reset`/`act` are the single-env forms. `temperature=0` is
    greedy decoding."""

    def __init__(self, policy: Policy, temperature: float = 0.0, use_cache: bool = True,
                 generator: torch.Generator | None = None) -> None:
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

    @torch.inference_mode()
    def reset_batch(self, contexts: Sequence[tuple[str, Mapping[str, Mapping], Mapping]]) -> None:
        policy, cfg = self.policy, self.policy.config
        prompts, prompt_assets, meta_infos = zip(*contexts)
        policy.eval()
        self.action_tokenizers = [ActionTokenizer.from_meta_info(m, cfg.action_dims) for m in meta_infos]
        self.obj_ids = [[int(k) for k in m["obj_id_to_info"]] for m in meta_infos]
        rows = [prompt_arrays(p, prompt_assets_to_objects(a), self.prompt_tokenizer, cfg.max_prompt_tokens)
                for p, a in zip(prompts, prompt_assets)]
        t = {k: v.to(self.device) for k, v in pad_prompts(rows).items()}
        prompt = policy.embed_prompt(t["prompt_ids"], t["prompt_is_obj"], t["prompt_valid"],
                                     t["prompt_crops"], t["prompt_bboxes"], t["prompt_views"])
        b = len(prompts)
        self.cache = [{} for _ in policy.decoder.blocks] if self.use_cache else None
        self.history: list[torch.Tensor] = []  # token chunks, for the uncached path
        self.key_valid = torch.zeros(b, 0, dtype=torch.bool, device=self.device)
        self.n_stream = torch.zeros(b, dtype=torch.long, device=self.device)
        self.n_fed = 0
        self.last_hidden = prompt.new_zeros(b, cfg.embed_dim)
        self.pending: torch.Tensor | None = None  # action token(s) of the previous step, not yet fed
        if cfg.cross_attention:
            self.memory, self.memory_mask = prompt, t["prompt_valid"][:, None]
        else:
            self.memory = self.memory_mask = None
            self._feed(prompt, t["prompt_valid"])

    @torch.inference_mode()
    def act_batch(self, observations: Sequence[Mapping[str, Any] | None]) -> list[dict[str, np.ndarray] | None]:
        """One action per env. A finished env (obs None) is fed an empty observation to keep the batch in
        lockstep; its state no longer matters and it gets None."""
        policy = self.policy
        views = [ObjectView.empty() if o is None else extract_objects(o["rgb"], o["segm"], ids)
                 for o, ids in zip(observations, self.obj_ids)]
        crops, bboxes, mask = (x.to(self.device) for x in pad_objects(
            [v.crops[None] for v in views], [v.bboxes[None] for v in views], [v.mask[None] for v in views]))
        ee = torch.tensor([0 if o is None else int(np.asarray(o["ee"]).reshape(-1)[0]) for o in observations],
                          device=self.device)
        obs, obs_valid = policy.embed_observations(crops, bboxes, mask, ee)
        chunk, valid = obs[:, 0], obs_valid[:, 0]
        if self.pending is not None:
            chunk = torch.cat([self.pending.to(chunk.dtype), chunk], dim=1)
            valid = torch.cat([torch.ones_like(valid[:, : self.pending.shape[1]]), valid], dim=1)
        self._feed_stream(chunk, valid)

        n_dims = len(policy.bins)
        if policy.config.autoregressive_actions:
            bins = []
            for d in range(n_dims):
                bins.append(self._sample(policy.action_logits(self.last_hidden, d)))
                token = policy.action_embed[d](bins[-1])[:, None]
                if d < n_dims - 1:
                    self._feed_stream(token)
            self.pending = token
            tokens = torch.stack(bins, dim=-1)
        else:
            tokens = torch.stack([self._sample(policy.action_logits(self.last_hidden, d))
                                  for d in range(n_dims)], dim=-1)
            self.pending = policy.embed_actions(tokens)
        self.last_tokens = tokens.cpu()  # (B, D) bins of this step, for logging and tests
        return [None if o is None else tok.decode(row)
                for o, tok, row in zip(observations, self.action_tokenizers, self.last_tokens)]

    # ----------------------------------------------------------------------------------------- internals

    def _sample(self, logits: torch.Tensor) -> torch.Tensor:
        if self.temperature <= 0:
            return logits.argmax(-1)
        probs = torch.softmax(logits.float() / self.temperature, dim=-1)
        return torch.multinomial(probs, 1, generator=self.generator).squeeze(-1)

    def _feed_stream(self, chunk: torch.Tensor, valid: torch.Tensor | None = None) -> None:
        """Observation/action tokens: add their running-count positions, then feed. `valid=None` means every
        token is valid (action tokens); their positions then follow from the count alone."""
        n = chunk.shape[1]
        self.n_fed += n  # bounds every position fed so far, so the exact check is needed only near the limit
        if valid is None and self.n_fed <= self.policy.config.max_stream_tokens:
            pos = self.n_stream[:, None] + torch.arange(n, device=self.device)
            self.n_stream = self.n_stream + n
        else:
            if valid is None:
                valid = torch.ones(chunk.shape[:2], dtype=torch.bool, device=self.device)
            pos = self.policy.stream_positions(valid, offset=self.n_stream)
            self.n_stream = self.n_stream + valid.sum(1)
        self._feed(chunk + self.policy.stream_pos(pos), valid)

    def _feed(self, chunk: torch.Tensor, valid: torch.Tensor | None) -> None:
        """Run the decoder on a new chunk and remember, per env, the output at its last valid token (where the
        next action dimension is read). `valid=None`: every token is valid.

        A single env drops its invalid tokens (objects not visible in a view) instead of masking them: nothing
        ever attends to them, so the outputs are the same, and its sequence then has no padding at all, so a
        one-token call needs no attention mask and its output is simply the last one."""
        decoder = self.policy.decoder
        if chunk.shape[0] == 1 and valid is not None:
            chunk, valid = chunk[:, valid[0]], None
            if chunk.shape[1] == 0:
                return
        b, n = chunk.shape[:2]
        new_keys = torch.ones(b, n, dtype=torch.bool, device=self.device) if valid is None else valid
        self.key_valid = torch.cat([self.key_valid, new_keys], dim=1)
        if self.use_cache:
            if n == 1 and valid is None:  # a new valid last token may see every valid key: no causal part
                mask = None if b == 1 else self.key_valid[:, None]
            else:
                mask = causal_mask(self.key_valid, n)
            h = decoder(chunk, mask, self.memory, self.memory_mask, self.cache)
        else:
            self.history.append(chunk)
            full = torch.cat(self.history, dim=1)
            h = decoder(full, causal_mask(self.key_valid, full.shape[1]), self.memory, self.memory_mask)
            h = h[:, -n:]
        if valid is None:
            self.last_hidden = h[:, -1].to(self.last_hidden.dtype)
            return
        has_valid = valid.any(1)
        last = (valid.long() * torch.arange(1, n + 1, device=valid.device)).argmax(1)
        picked = h[torch.arange(b, device=h.device), last]
        self.last_hidden = torch.where(has_valid[:, None], picked.to(self.last_hidden.dtype), self.last_hidden)
