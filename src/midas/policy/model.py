"""The MIDAS policy and its baselines in one file: embeddings, a GPT-style decoder, action heads, loss,
and safetensors checkpoints. One idea over 500 lines by design, as nanoGPT's model.py: the policy end to end, so a
reader follows a token from its embedding to the loss and to decoding in one file.

Sequence (decoder-only variants "midas", "gato_obj"):

    [prompt tokens] [obs tokens of step 0] [action tokens of step 0] [obs tokens of step 1] ...

Encoder-decoder variants ("vima", "midas_encdec") drop the prompt prefix and read the prompt through
cross-attention instead. Action tokens per step:
  * autoregressive (MIDAS): one token per action dimension, token d = embedding of the bin of dimension d.
    The logits of dimension d are read from the token before it (the last observation token for d = 0), so
    a place coordinate is predicted knowing the pick already chosen (fixes mixed pick/place modes, Fig. 5).
  * independent (VIMA, Gato OBJ): one token per step embedding the whole action; all dimensions are read
    from the last observation token of the step, each by its own head.

Padding (missing objects, short prompts, short trajectories) is masked out of attention and takes no
position ids: position = running count of valid tokens, so outputs do not depend on batch composition.

Training runs the whole sequence at once (`forward`); closed-loop decoding grows it a chunk at a time (`start`,
then `decode_step` per step, with or without the KV cache). Both build it with the same helpers: `_context`
(prompt as prefix or as cross-attention memory), `_positioned` (stream positions) and `causal_mask`."""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors import SafetensorError
from safetensors.torch import load_file
from safetensors.torch import save as safetensors_save

from midas.data.objects import TURN_CLASSES
from midas.errors import DamagedError
from midas.files import POLICY_FILES, SKIP_ENV, check_sha256, recorded_sha256, write_checksums
from midas.policy.actions import DIMS_6, DIMS_12
from midas.policy.collate import Batch, ObservationInputs, PromptInputs
from midas.policy.config import MATCH_FEATURES, PolicyConfig
from midas.policy.object_encoder import CropViT, ObjectEncoder, encode_valid, encode_valid_crops, encode_valid_parts
from midas.policy.prompt_encoder import PromptEncoder
from midas.policy.start_context import StartContext

KIND_PROMPT, KIND_OBS, KIND_ACTION = 0, 1, 2
MATCH_TEMPERATURE = 0.1  # of the matching loss's cosine scores: a 0.1 margin in cosine is one nat
LM_PREFIX = "prompt_encoder.lm."
WEIGHTS_FORMAT = "midas-policy"  # the weights file's metadata "format"


# ----------------------------------------------------------------------------------------------- decoder


class Attention(nn.Module):
    """Bias-free multi-head attention. Self-attention writes its new keys/values into `cache`; cross-attention
    computes the prompt's keys/values once and keeps them in `cache` (the prompt does not change).

    The self-attention cache is one preallocated (2, B, H, capacity, head_dim) buffer that doubles when full, so
    appending a token writes one slot: with torch.cat every cached call copied the whole history twice, which
    was the largest cost after the matmuls of a one-token step."""

    def __init__(self, dim: int, n_heads: int, dropout: float, cross: bool) -> None:
        super().__init__()
        self.n_heads, self.dropout, self.cross = n_heads, dropout, cross
        self.q = nn.Linear(dim, dim, bias=False)
        self.kv = nn.Linear(dim, 2 * dim, bias=False)
        self.proj = nn.Linear(dim, dim, bias=False)

    def _heads(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        return x.view(b, n, self.n_heads, d // self.n_heads).transpose(1, 2)

    def forward(
        self, x: torch.Tensor, source: torch.Tensor, mask: torch.Tensor | None, cache: dict | None
    ) -> torch.Tensor:
        """x (B, Lq, E) queries; source (B, Lk, E) keys/values input; mask bool (B, 1|Lq, Lk), True = attend,
        or None when every query may see every key (one query after an all-valid sequence)."""
        q = self._heads(self.q(x))
        if cache is None:
            k, v = (self._heads(t) for t in self.kv(source).chunk(2, dim=-1))
        elif self.cross:
            if "k" not in cache:
                cache["k"], cache["v"] = (self._heads(t) for t in self.kv(source).chunk(2, dim=-1))
            k, v = cache["k"], cache["v"]
        else:
            k, v = self._append(self.kv(source), cache)
        y = F.scaled_dot_product_attention(
            q,
            k,
            v,
            attn_mask=None if mask is None else mask.unsqueeze(1),
            dropout_p=self.dropout if self.training else 0.0,
        )
        return F.dropout(self.proj(y.transpose(1, 2).flatten(2)), self.dropout, self.training)

    def _append(self, kv: torch.Tensor, cache: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """Write new (B, n, 2E) keys/values after the cached ones; return views of all keys and values so far."""
        b, n, _ = kv.shape
        start = cache.get("length", 0)
        end = start + n
        buffer = cache.get("buffer")
        if buffer is None or buffer.shape[3] < end:
            grown = kv.new_empty(2, b, self.n_heads, max(2 * end, 64), kv.shape[-1] // (2 * self.n_heads))
            if buffer is not None:
                grown[:, :, :, :start] = buffer[:, :, :, :start]
            cache["buffer"] = buffer = grown
        buffer[:, :, :, start:end] = kv.view(b, n, 2, self.n_heads, -1).permute(2, 0, 3, 1, 4)
        cache["length"] = end
        return buffer[0, :, :, :end], buffer[1, :, :, :end]


class GEGLU(nn.Module):
    """Bias-free gated-GELU feed-forward, 4x expansion (VIMA's decoder MLP)."""

    def __init__(self, dim: int, dropout: float) -> None:
        super().__init__()
        self.up = nn.Linear(dim, 8 * dim, bias=False)
        self.down = nn.Linear(4 * dim, dim, bias=False)
        self.dropout = dropout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a, gate = self.up(x).chunk(2, dim=-1)
        return F.dropout(self.down(a * F.gelu(gate)), self.dropout, self.training)


class Block(nn.Module):
    """Pre-LN attention + feed-forward. A cross block attends to the prompt (`memory`), a self block to the
    sequence itself."""

    def __init__(self, dim: int, n_heads: int, dropout: float, cross: bool) -> None:
        super().__init__()
        self.cross = cross
        self.ln_1 = nn.LayerNorm(dim)
        self.attn = Attention(dim, n_heads, dropout, cross)
        self.ln_2 = nn.LayerNorm(dim)
        self.mlp = GEGLU(dim, dropout)

    def forward(
        self,
        x: torch.Tensor,
        mask: torch.Tensor | None,
        memory: torch.Tensor | None,
        memory_mask: torch.Tensor | None,
        cache: dict | None,
    ) -> torch.Tensor:
        h = self.ln_1(x)
        if self.cross:
            x = x + self.attn(h, memory, memory_mask, cache)
        else:
            x = x + self.attn(h, h, mask, cache)
        return x + self.mlp(self.ln_2(x))


class Decoder(nn.Module):
    """2 * n_layers blocks; in the encoder-decoder variants every layer is (cross block, self block)."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        e, h, p = config.embed_dim, config.n_heads, config.dropout
        self.blocks = nn.ModuleList(
            Block(e, h, p, cross=config.cross_attention and i % 2 == 0) for i in range(2 * config.n_layers)
        )
        self.ln_f = nn.LayerNorm(e)

    def forward(
        self,
        x: torch.Tensor,
        mask: torch.Tensor | None,
        memory: torch.Tensor | None = None,
        memory_mask: torch.Tensor | None = None,
        cache: list[dict] | None = None,
    ) -> torch.Tensor:
        for i, block in enumerate(self.blocks):
            x = block(x, mask, memory, memory_mask, None if cache is None else cache[i])
        return self.ln_f(x)


def causal_mask(key_valid: torch.Tensor, n_query: int) -> torch.Tensor:
    """(B, K) key validity -> bool (B, n_query, K) for queries at the last n_query positions: attend to valid
    keys at or before oneself. A token always sees itself, so a padding query (output unused) never has an
    empty row, which would give NaN."""
    k = key_valid.shape[1]
    q_idx = torch.arange(k - n_query, k, device=key_valid.device)[:, None]
    k_idx = torch.arange(k, device=key_valid.device)[None, :]
    return (key_valid[:, None, :] & (k_idx <= q_idx)) | (k_idx == q_idx)


def inverse_dynamics_mask(key_valid: torch.Tensor, kinds: torch.Tensor) -> torch.Tensor:
    """BERT-style masked pretraining (the paper's "masked pretrain" ablation): every token sees all
    observations, past and future, but action tokens are seen only causally and only by action tokens.
    Observation tokens thus never mix in actions, so no target can leak to its own prediction through a
    later observation. (The prompt is replaced by a learned mask token before this.)"""
    k = key_valid.shape[1]
    idx = torch.arange(k, device=key_valid.device)
    causal = idx[None, :] <= idx[:, None]
    key_is_action = (kinds == KIND_ACTION)[None, :]
    query_is_action = (kinds == KIND_ACTION)[:, None]
    allowed = ~key_is_action | (query_is_action & causal)
    return (key_valid[:, None, :] & allowed) | (idx[None, :] == idx[:, None])


def last_valid_index(valid: torch.Tensor) -> torch.Tensor:
    """(B, K) -> (B, K): index of the last valid token at or before each position (0 if none)."""
    idx = torch.arange(valid.shape[1], device=valid.device).expand_as(valid)
    return torch.where(valid, idx, torch.full_like(idx, -1)).cummax(dim=1).values.clamp(min=0)


# ------------------------------------------------------------------------------------------------ policy


@dataclass
class PolicyOutput:
    # Mean cross-entropy over valid (step, dim) tokens: trajectory_loss.sum() / trajectory_tokens.sum().
    loss: torch.Tensor
    logits: list[torch.Tensor]  # per action dimension, (B, T, bins_d)
    accuracy: torch.Tensor  # (D,) per-dimension argmax accuracy over valid steps
    # Per trajectory (B,): summed cross-entropy of its valid action tokens and their count, so that validation can
    # also average them per task (one mean over 13 tasks hides a task that stops learning while the others go on).
    trajectory_loss: torch.Tensor
    trajectory_tokens: torch.Tensor
    # What training minimises: `loss` plus match_weight x `match_loss` plus turn_weight x `turn_loss` (the loss itself
    # when both are off).
    objective: torch.Tensor
    # Prompt-to-scene matching (`Policy._match_loss`): cross-entropy and argmax accuracy over the prompt object
    # tokens that have a target; None when the policy has no matching head or the batch no targets.
    match_loss: torch.Tensor | None = None
    match_accuracy: torch.Tensor | None = None
    # The turn between a prompt's before/after pictures (`Policy._turn_loss`): cross-entropy and argmax accuracy over
    # the after-picture tokens that have a target; None when the policy has no turn loss or the batch no targets.
    turn_loss: torch.Tensor | None = None
    turn_accuracy: torch.Tensor | None = None


@dataclass
class PromptObjects:
    """What the table's tokens take from the prompt under `match_inject`: each prompt object token's unit matching
    key and its context (`match_context` of its prompt token), both zero at words and padding."""

    keys: torch.Tensor  # (B, P, width)
    context: torch.Tensor  # (B, P, E)
    views: torch.Tensor  # long (B, P)
    valid: torch.Tensor  # bool (B, P): the prompt's object tokens


@dataclass
class DecodeState:
    """A batch of episodes mid-decoding: what `Policy.decode_step` appends to, one chunk of tokens at a time.

    With the KV cache the decoder's past keys/values live in `cache` and a call runs only the new tokens;
    without it `history` keeps every chunk and each call re-runs them all (slower, the same outputs)."""

    memory: torch.Tensor | None  # (B, P, E) prompt read by cross-attention, None when it is the prefix
    memory_mask: torch.Tensor | None  # (B, 1, P)
    cache: list[dict] | None  # per decoder block, None = no KV cache
    key_valid: torch.Tensor  # bool (B, K): every token fed so far, prompt prefix included
    n_stream: torch.Tensor  # long (B,): stream positions used so far
    last_hidden: torch.Tensor  # (B, E) decoder output at each episode's last valid token: the next dim reads it
    history: list[torch.Tensor] = field(default_factory=list)  # chunks fed so far, for the uncached path
    pending: torch.Tensor | None = None  # the previous step's action token(s), fed with the next observation
    prompt_objects: PromptObjects | None = None  # under match_inject, what each observation takes from the prompt
    start: torch.Tensor | None = None  # under start_inject, the first observation's object tokens (B, 1, N, V, E)
    n_fed: int = 0  # stream tokens fed, valid or not: bounds every position so far


def sample_bins(logits: torch.Tensor, temperature: float, generator: torch.Generator | None) -> torch.Tensor:
    """(B, bins) logits -> (B,) bins: argmax at temperature 0, else a draw from softmax(logits / temperature)."""
    if temperature <= 0:
        return logits.argmax(-1)
    probs = torch.softmax(logits.float() / temperature, dim=-1)
    return torch.multinomial(probs, 1, generator=generator).squeeze(-1)


class Policy(nn.Module):
    """A multimodal-prompt policy; the variant and every ablation come from `PolicyConfig`."""

    def __init__(self, config: PolicyConfig, load_lm: bool = True) -> None:
        """`load_lm=False` builds the prompt LM's architecture without reading its pretrained weights (used
        when a checkpoint carries them, and for parameter counts)."""
        super().__init__()
        self.config = config
        e = config.embed_dim
        self.dims = DIMS_6 if config.action_dims == 6 else DIMS_12
        self.bins = [d.bins for d in self.dims]
        self.object_encoder = ObjectEncoder(
            e,
            config.vit_width,
            config.vit_layers,
            config.vit_heads,
            config.dropout,
            bbox_fourier=config.bbox_fourier,
            activation=config.object_activation,
        )
        self.prompt_encoder = PromptEncoder(config, pretrained=load_lm)
        # Tool type (suction / spatula), appended to every observation token as VIMA does.
        self.ee_embed = nn.Embedding(2, 2)
        self.obs_fuse = nn.Linear(e + 2, e)
        if config.autoregressive_actions:
            self.action_embed = nn.ModuleList(nn.Embedding(n, e) for n in self.bins)
        else:  # one token per step from the de-discretised action (bin / n), like VIMA's action encoder
            self.action_mlp = nn.Sequential(nn.Linear(len(self.bins), e), nn.ReLU(), nn.Linear(e, e))
        self.register_buffer("bin_counts", torch.tensor(self.bins, dtype=torch.float32), persistent=False)
        self.prompt_pos = nn.Embedding(config.max_prompt_tokens, e)
        self.stream_pos = nn.Embedding(config.max_stream_tokens, e)
        self.mask_token = nn.Parameter(torch.zeros(e))  # stands in for the whole prompt in masked pretraining
        self.drop = nn.Dropout(config.dropout)
        self.decoder = Decoder(config)
        self.heads = nn.ModuleList(
            nn.Sequential(nn.Linear(e, config.head_hidden), nn.ReLU(), nn.Linear(config.head_hidden, n))
            for n in self.bins
        )
        # Projection of the matching features where a prompt object and its table object should agree (`_match_loss`).
        width = config.vit_width if config.match_features == "vit" else e
        matching = config.match_weight > 0 or config.match_inject
        self.match_head = nn.Linear(width, width, bias=False) if matching else None
        self.match_context = nn.Linear(e, e, bias=False) if config.match_inject else None
        # The turn from a before- to an after-picture, read off both pictures' matching features (`_turn_logits`).
        turning = config.turn_weight > 0 or config.turn_inject
        own = turning and config.turn_features == "own"
        self.turn_vit = CropViT(config.vit_width, config.vit_layers, config.vit_heads, config.dropout) if own else None
        turn_width = config.vit_width if own else width
        h = config.head_hidden
        self.turn_head = (
            nn.Sequential(nn.Linear(2 * turn_width, h), nn.GELU(), nn.Linear(h, TURN_CLASSES)) if turning else None
        )
        self.turn_context = nn.Linear(TURN_CLASSES, e, bias=False) if config.turn_inject else None
        # Each object's token from the episode's first observation, handed to its later tokens (start_context.py).
        self.start_context = StartContext(e) if config.start_inject else None
        self._init_weights()
        start = None if self.start_context is None else self.start_context.proj
        for context in (self.match_context, self.turn_context, start):  # the policy starts as if it had none of them
            if context is not None:
                nn.init.zeros_(context.weight)

    def _init_weights(self) -> None:
        """GPT-2 style: N(0, 0.02) for new linears/embeddings, residual projections scaled by depth. The
        pretrained LM keeps its weights."""
        lm = set(self.prompt_encoder.lm.modules())
        n_blocks = len(self.decoder.blocks)
        for name, module in self.named_modules():
            if module in lm:
                continue
            if isinstance(module, (nn.Linear, nn.Embedding)):
                std = 0.02 / math.sqrt(2 * n_blocks) if name.endswith(("attn.proj", "mlp.down")) else 0.02
                nn.init.normal_(module.weight, 0.0, std)
                if getattr(module, "bias", None) is not None:
                    nn.init.zeros_(module.bias)

    @property
    def n_action_tokens(self) -> int:
        """Action tokens per step in the sequence."""
        return len(self.bins) if self.config.autoregressive_actions else 1

    # -------------------------------------------------------------------------------------- embeddings

    def embed_prompt(self, prompt: PromptInputs) -> torch.Tensor:
        """Flat prompt rows -> (B, P, E) prompt tokens with prompt positions added."""
        return self._embed_prompt(prompt, match=False)[0]

    def _embed_prompt(
        self, prompt: PromptInputs, match: bool
    ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """Prompt tokens (with the turn context under `turn_inject`); if `match`, what the matching reads of its
        objects (B, P, width), zeros at words; and, with a turn head, its logits (B, P, TURN_CLASSES), else None."""
        valid = prompt.is_obj & prompt.valid
        turning = self.turn_head is not None
        own = self.turn_vit is not None
        obj, features = self._encode_objects(
            prompt.crops, prompt.bboxes, prompt.views, valid, match or (turning and not own)
        )
        tokens = self.prompt_encoder(prompt.ids, obj, prompt.is_obj, prompt.valid)
        pos = (prompt.valid.long().cumsum(1) - 1).clamp(min=0)
        tokens = tokens + self.prompt_pos(pos)
        turn = None
        if turning:
            paired = (prompt.pair >= 0) & prompt.valid & prompt.is_obj  # after-pictures with a before-picture
            seen = encode_valid_crops(self.turn_vit, prompt.crops, valid) if own else features
            turn = self._turn_logits(seen, prompt.pair, paired)
            if self.turn_context is not None:
                tokens = tokens + self._turn_context(turn, paired).to(tokens.dtype)
        return tokens, features if match else None, turn

    def _turn_logits(self, features: torch.Tensor, pair: torch.Tensor, paired: torch.Tensor) -> torch.Tensor:
        """(B, P, TURN_CLASSES): at each after-picture object token with a before-picture (`PromptInputs.pair`), the
        turn head's logits of the turn between the two, from both tokens' `features` (the matching features, or the
        turn's own crop ViT's under `turn_features="own"`); zeros elsewhere.

        Why: T9 twist shows its unstated angle only as before/after pictures, and action training left the crop
        features hardly better than random ones at naming it, while a fresh crop ViT trained on the angle alone names
        it (benchmarks/twist_probe.py; numbers in docs/policy.md). As `_match_loss` did for T16/T17's matching, this
        asks the object encoder for it directly. One head reads the concatenated pair: the turn is a difference of
        the two pictures, which no map of one picture alone can give."""
        before = features.gather(1, pair.clamp(min=0)[..., None].expand_as(features))
        return self.turn_head(torch.cat([before, features], dim=-1)) * paired[..., None]

    def _turn_context(self, logits: torch.Tensor, paired: torch.Tensor) -> torch.Tensor:
        """(B, P, E): at each after-picture token with a before-picture, `turn_context` of the prompt's turn, the
        softmax of its pairs' mean logits (every demonstration shows the same turn, so their average is the surer
        reading); zeros elsewhere and, at initialisation, everywhere.

        Why the after-pictures' tokens: the turn is a fact of the prompt, so it goes where the prompt is read (the
        prefix, or the cross-attention memory), computed once per episode at `start`; the decoder already attends to
        those tokens to find the angle, and now reads it off them instead of comparing two pictures."""
        mean = logits.sum(1) / paired.sum(1, keepdim=True).clamp(min=1)
        return self.turn_context(mean.float().softmax(-1))[:, None] * paired[..., None]

    def embed_observations(
        self, obs: ObservationInputs, prompt_objects: PromptObjects | None = None, start: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, T, N, V, ...) object slots -> tokens (B, T, V*N, E) and validity (B, T, V*N), all front tokens
        before all top tokens. The tool embedding is fused into every token; under `match_inject`, the context of
        the prompt objects each slot looks like (`prompt_objects`); under `start_inject`, each slot's start
        (`start`, the episode's first object tokens; None: these observations' own first step)."""
        return self._embed_observations(obs, prompt_objects, match=prompt_objects is not None, start=start)[:2]

    def _embed_observations(
        self,
        obs: ObservationInputs,
        prompt_objects: PromptObjects | None,
        match: bool,
        start: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Observation tokens, their validity, and, if `match`, what the matching reads per slot (B, T, N, V, width)."""
        mask, ee = obs.mask, obs.ee
        views = torch.arange(mask.shape[-1], device=mask.device)
        slots, match = self._encode_objects(obs.crops, obs.bboxes, views, mask, match)  # (B, T, N, V, E)
        if self.start_context is not None:  # from the object tokens alone: where each object stood, what it looked like
            first = slots[:, :1] if start is None else start
            slots = slots + self.start_context(first, slots.shape[2]).to(slots.dtype)
        if prompt_objects is not None:
            slots = slots + self._matched_context(match, mask, prompt_objects).to(slots.dtype)
        b, t, n, v, e = slots.shape
        tokens = slots.transpose(2, 3).reshape(b, t, v * n, e)
        valid = mask.transpose(2, 3).reshape(b, t, v * n)
        tool = self.ee_embed(ee)[:, None, None, :].expand(b, t, v * n, 2)
        return self.obs_fuse(torch.cat([tokens, tool.to(tokens.dtype)], dim=-1)), valid, match

    def _prompt_objects(self, prompt: PromptInputs, tokens: torch.Tensor, features: torch.Tensor) -> PromptObjects:
        """`PromptObjects` of embedded prompt tokens (B, P, E) and their objects' matching features (B, P, width)."""
        valid = prompt.is_obj & prompt.valid
        keys = F.normalize(self.match_head(features).float(), dim=-1) * valid[..., None]
        return PromptObjects(keys, self.match_context(tokens) * valid[..., None], prompt.views, valid)

    def _matched_context(self, table: torch.Tensor, mask: torch.Tensor, prompt: PromptObjects) -> torch.Tensor:
        """(B, T, N, V, E): for each table slot, the prompt objects' context weighted by how much this slot, of the
        step's visible slots in that view, is the one that looks like each of them (a softmax over the table, as the
        matching loss trains it).

        Why: with the matching loss alone the crop features learn the matching (the probe's 97% on T17) but the
        decoder still has to carry it out, comparing pictures through two attention blocks; this hands it the
        result, so "the table object that looks like base_obj_1" is one token's own feature. Its measured effect
        (the released recipe's switch) is in docs/results.md and docs/policy.md."""
        keys = F.normalize(self.match_head(table).float(), dim=-1)  # (B, T, N, V, width)
        scores = torch.einsum("btnvw,bpw->btnvp", keys, prompt.keys) / MATCH_TEMPERATURE
        scores = scores.masked_fill(~mask[..., None], -1e4)  # -1e4, not -inf: a view may have no visible slot
        weights = scores.softmax(dim=2) * mask[..., None]
        views = torch.arange(mask.shape[-1], device=mask.device)
        same_view = (prompt.views[:, None, :] == views[None, :, None]) & prompt.valid[:, None, :]  # (B, V, P)
        weights = weights * same_view[:, None, None]
        return torch.einsum("btnvp,bpe->btnve", weights, prompt.context.float())

    def _encode_objects(
        self, crops: torch.Tensor, bboxes: torch.Tensor, views: torch.Tensor, valid: torch.Tensor, match: bool
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """`encode_valid`'s tokens, and, if `match` (training with a matching head, or decoding with the matched
        context), the features `match_features` names; a policy acting without the context skips gathering them."""
        if not match:
            return encode_valid(self.object_encoder, crops, bboxes, views, valid), None
        token, *parts = encode_valid_parts(self.object_encoder, crops, bboxes, views, valid)
        return token, parts[MATCH_FEATURES.index(self.config.match_features)]

    def embed_actions(self, bins: torch.Tensor) -> torch.Tensor:
        """(..., D) bins -> (..., A, E) action tokens, A = D (autoregressive) or 1."""
        if self.config.autoregressive_actions:
            return torch.stack([emb(bins[..., d]) for d, emb in enumerate(self.action_embed)], dim=-2)
        return self.action_mlp(bins.float() / self.bin_counts).unsqueeze(-2)

    def stream_positions(self, valid: torch.Tensor, offset: torch.Tensor | None = None) -> torch.Tensor:
        """Position ids of observation/action tokens: the running count of valid ones (plus `offset`, the
        count already consumed, during incremental inference)."""
        pos = valid.long().cumsum(1) - 1
        if offset is not None:
            pos = pos + offset[:, None]
        if int(pos.max()) >= self.config.max_stream_tokens:
            raise ValueError(
                f"sequence needs {int(pos.max()) + 1} positions > max_stream_tokens={self.config.max_stream_tokens}"
            )
        return pos.clamp(min=0)

    def action_logits(self, h: torch.Tensor, dim: int) -> torch.Tensor:
        return self.heads[dim](h)

    # ---------------------------------------------------------------------------------- sequence building

    def _context(
        self, prompt: torch.Tensor, prompt_valid: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """Where the prompt goes: (sequence prefix, its validity, cross-attention memory, memory mask). The
        encoder-decoder variants read it as memory and start the sequence empty; the others prefix it."""
        if self.config.cross_attention:
            empty = prompt[:, :0]
            return empty, prompt_valid[:, :0], self.drop(prompt), prompt_valid[:, None]
        return prompt, prompt_valid, None, None

    def _positioned(
        self, tokens: torch.Tensor, valid: torch.Tensor, offset: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Observation/action tokens with their stream positions added (`offset`: positions already used)."""
        return tokens + self.stream_pos(self.stream_positions(valid, offset))

    # ---------------------------------------------------------------------------------------- training

    def forward(self, batch: Batch, attention: str = "causal") -> PolicyOutput:
        """Teacher-forced logits for every (step, dim), the loss and per-dim accuracies.

        attention="causal" is imitation / inverse-dynamics training; "masked" is the BERT-style ablation: the
        prompt is replaced by one learned mask token and `inverse_dynamics_mask` lets every position see all
        observations while actions stay causal."""
        if attention not in ("causal", "masked"):
            raise ValueError(f"attention must be 'causal' or 'masked', got {attention!r}")
        b, t = batch.step_valid.shape
        matching = self.match_head is not None
        if attention == "masked":
            prompt = self.mask_token.expand(b, 1, -1)
            prompt_valid = torch.ones(b, 1, dtype=torch.bool, device=prompt.device)
            prompt_objects = turn = None
        else:
            prompt, prompt_objects, turn = self._embed_prompt(batch.prompt, matching)
            prompt_valid = batch.prompt_valid

        inject = None
        if self.match_context is not None and prompt_objects is not None:
            inject = self._prompt_objects(batch.prompt, prompt, prompt_objects)
        obs, obs_valid, table = self._embed_observations(batch.observations, inject, matching)
        obs_valid = obs_valid & batch.step_valid[..., None]
        acts = self.embed_actions(batch.actions)
        q, a = obs.shape[2], acts.shape[2]
        stream = torch.cat([obs, acts.to(obs.dtype)], dim=2).flatten(1, 2)  # (B, T*(Q+A), E)
        stream_valid = torch.cat([obs_valid, batch.step_valid[..., None].expand(b, t, a)], dim=2).flatten(1)
        prefix, prefix_valid, memory, memory_mask = self._context(prompt, prompt_valid)
        x = torch.cat([prefix, self._positioned(stream, stream_valid)], dim=1)
        valid = torch.cat([prefix_valid, stream_valid], dim=1)
        offset = prefix.shape[1]
        kinds = torch.tensor([KIND_PROMPT] * offset + ([KIND_OBS] * q + [KIND_ACTION] * a) * t, device=x.device)
        mask = causal_mask(valid, x.shape[1]) if attention == "causal" else inverse_dynamics_mask(valid, kinds)
        h = self.decoder(self.drop(x), mask, memory, memory_mask)

        # Dimension d of step t is read from the last valid token before the step's action token d
        # (autoregressive) or before its single action token (independent heads).
        step_start = offset + torch.arange(t, device=x.device) * (q + a)
        dims = torch.arange(len(self.bins), device=x.device)
        per_dim = dims if self.config.autoregressive_actions else torch.zeros_like(dims)
        before = step_start[:, None] + q - 1 + per_dim[None, :]
        read = last_valid_index(valid)[:, before.flatten()]  # (B, T*D)
        h_read = h.gather(1, read[..., None].expand(-1, -1, h.shape[-1])).view(b, t, len(self.bins), -1)
        logits = [self.action_logits(h_read[:, :, d], d) for d in range(len(self.bins))]
        out = self._loss(logits, batch.actions, batch.step_valid)
        objective, extra = out.loss, {}
        # Each auxiliary loss: off, or no prompt (masked), or no target in this batch (twist's for matching, say).
        if self.config.match_weight > 0 and prompt_objects is not None and table is not None:
            match = self._match_loss(prompt_objects, batch, table[:, 0], batch.obs_mask[:, 0])
            if match is not None:
                objective = objective + self.config.match_weight * match[0]
                extra.update(match_loss=match[0], match_accuracy=match[1])
        if self.config.turn_weight > 0 and turn is not None:
            turned = self._turn_loss(turn, batch)
            if turned is not None:
                objective = objective + self.config.turn_weight * turned[0]
                extra.update(turn_loss=turned[0], turn_accuracy=turned[1])
        return dataclasses.replace(out, objective=objective, **extra) if extra else out

    def _turn_loss(self, logits: torch.Tensor, batch: Batch) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Cross-entropy of the turn head's logits (`_turn_logits`) at each after-picture token with a target
        (`Batch.prompt_turn`), with accuracy; None when no token has one. A symmetric shape's turn has several right
        classes (a square turned by 90° looks unturned): the loss is that of their summed probability."""
        target = batch.prompt_turn
        use = (batch.prompt_pair >= 0) & batch.prompt_is_obj & batch.prompt_valid & target.any(-1)
        if not bool(use.any()):
            return None
        lg, right = logits[use].float(), target[use]
        loss = (lg.logsumexp(-1) - lg.masked_fill(~right, float("-inf")).logsumexp(-1)).mean()
        return loss, right.gather(-1, lg.argmax(-1, keepdim=True)).float().mean().detach()

    def _match_loss(
        self, prompt_objects: torch.Tensor, batch: Batch, table: torch.Tensor, table_mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Cross-entropy of finding, for each prompt object token with a target (`Batch.prompt_match`), its table
        object among the step-0 objects of the same view, by cosine of `match_head` projections; with accuracy.

        Why: VIMA's objective rewards matching "the object in the prompt" with "the object on the table" only
        through the actions, and on the tasks that hinge on appearance (T16, T17: similar containers) the crop
        features never learned it; action training left them worse at it than random features, while a crop
        ViT trained on the matching alone learns it (benchmarks/prompt_match.py). This asks the object encoder for
        it directly, on the pairs the data already names (`midas.data.objects.scene_slots`). What it measured, at
        each weight, is in docs/policy.md ("Prompt-to-scene matching") and docs/results-history.md.

        Both sides are the crop ViT's features or the fusion MLP's outputs (`match_features`, `ObjectEncoder.encode`),
        never the token itself: which object it is should not depend on where it stands, and asking the token for
        that would fight the position path. table (B, N, V, width) and table_mask (B, N, V) are step 0's features
        and visibility; None when no prompt token has a visible target."""
        target, views = batch.prompt_match, batch.prompt_views
        rows = torch.arange(target.shape[0], device=target.device)[:, None]
        candidates = table.transpose(1, 2)[rows, views]  # (B, P, N, width): the table in each token's view
        visible = table_mask.transpose(1, 2)[rows, views]  # (B, P, N)
        safe = target.clamp(min=0, max=visible.shape[-1] - 1)
        use = (target >= 0) & batch.prompt_is_obj & batch.prompt_valid & visible.gather(-1, safe[..., None])[..., 0]
        if not bool(use.any()):
            return None
        query = F.normalize(self.match_head(prompt_objects[use]).float(), dim=-1)  # (M, width)
        keys = F.normalize(self.match_head(candidates[use]).float(), dim=-1)  # (M, N, width)
        scores = torch.einsum("mw,mnw->mn", query, keys) / MATCH_TEMPERATURE
        scores = scores.masked_fill(~visible[use], float("-inf"))
        loss = F.cross_entropy(scores, safe[use])
        return loss, (scores.argmax(-1) == safe[use]).float().mean().detach()

    def _loss(self, logits: list[torch.Tensor], targets: torch.Tensor, step_valid: torch.Tensor) -> PolicyOutput:
        """Cross-entropy of the valid (step, dim) tokens only (padding costs nothing), summed per trajectory; the
        loss is the batch's ratio of sums to token counts."""
        rows = step_valid.nonzero(as_tuple=True)[0]
        n_valid = rows.numel()
        sums = logits[0].new_zeros(step_valid.shape[0], dtype=torch.float32)
        accuracy = []
        for d, lg in enumerate(logits):
            lg_v, tg_v = lg[step_valid].float(), targets[..., d][step_valid]
            sums = sums.index_add(0, rows, F.cross_entropy(lg_v, tg_v, reduction="none"))
            accuracy.append((lg_v.argmax(-1) == tg_v).float().sum() / max(n_valid, 1))
        counts = step_valid.sum(1).float() * len(logits)
        loss = sums.sum() / counts.sum().clamp(min=1)
        return PolicyOutput(loss, logits, torch.stack(accuracy).detach(), sums.detach(), counts, objective=loss)

    # ------------------------------------------------------------------------------- closed-loop decoding

    @torch.inference_mode()
    def start(self, prompt: PromptInputs, use_cache: bool = True) -> DecodeState:
        """Encode each episode's prompt once and begin its sequence (call in eval mode). `use_cache=False`
        re-runs the whole sequence at every call instead of keeping keys/values."""
        tokens, features, _ = self._embed_prompt(prompt, match=self.match_context is not None)
        prefix, prefix_valid, memory, memory_mask = self._context(tokens, prompt.valid)
        b = tokens.shape[0]
        state = DecodeState(
            memory,
            memory_mask,
            cache=[{} for _ in self.decoder.blocks] if use_cache else None,
            key_valid=prefix_valid[:, :0],
            n_stream=prompt.valid.new_zeros(b, dtype=torch.long),
            last_hidden=tokens.new_zeros(b, self.config.embed_dim),
            prompt_objects=None if self.match_context is None else self._prompt_objects(prompt, tokens, features),
        )
        if memory is None:  # the prompt is the sequence's prefix
            self._feed(state, prefix, prefix_valid)
        return state

    @torch.inference_mode()
    def decode_step(
        self,
        state: DecodeState,
        obs: ObservationInputs,
        temperature: float = 0.0,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Append one observation (T = 1) per episode and decode its action: (B, D) bins.

        Autoregressive variants decode dimension by dimension, feeding each chosen bin back before reading the
        next; independent heads read every dimension at once. The step's last action token(s) wait in
        `state.pending` and go in with the next observation, as they follow in the training sequence."""
        if self.start_context is not None and state.start is None:  # the episode's first step: its start scene
            views = torch.arange(obs.mask.shape[-1], device=obs.mask.device)
            state.start = encode_valid(self.object_encoder, obs.crops, obs.bboxes, views, obs.mask)
        tokens, valid = self.embed_observations(obs, state.prompt_objects, state.start)
        chunk, valid = tokens[:, 0], valid[:, 0]
        if state.pending is not None:
            chunk = torch.cat([state.pending.to(chunk.dtype), chunk], dim=1)
            valid = torch.cat([torch.ones_like(valid[:, : state.pending.shape[1]]), valid], dim=1)
        self._feed_stream(state, chunk, valid)
        n_dims = len(self.bins)
        if not self.config.autoregressive_actions:
            bins = torch.stack(
                [sample_bins(self.action_logits(state.last_hidden, d), temperature, generator) for d in range(n_dims)],
                dim=-1,
            )
            state.pending = self.embed_actions(bins)
            return bins
        chosen = []
        for d in range(n_dims):
            chosen.append(sample_bins(self.action_logits(state.last_hidden, d), temperature, generator))
            token = self.action_embed[d](chosen[-1])[:, None]
            if d < n_dims - 1:
                self._feed_stream(state, token)
        state.pending = token
        return torch.stack(chosen, dim=-1)

    def _feed_stream(self, state: DecodeState, chunk: torch.Tensor, valid: torch.Tensor | None = None) -> None:
        """Observation/action tokens: add their positions, then feed. `valid=None` means every token is valid
        (action tokens): their positions then follow from the count alone, without the exact check's host sync,
        until the count nears the position limit."""
        n = chunk.shape[1]
        state.n_fed += n
        if valid is None and state.n_fed <= self.config.max_stream_tokens:
            chunk = chunk + self.stream_pos(state.n_stream[:, None] + torch.arange(n, device=chunk.device))
            state.n_stream = state.n_stream + n
        else:
            if valid is None:
                valid = torch.ones(chunk.shape[:2], dtype=torch.bool, device=chunk.device)
            chunk = self._positioned(chunk, valid, offset=state.n_stream)
            state.n_stream = state.n_stream + valid.sum(1)
        self._feed(state, chunk, valid)

    def _feed(self, state: DecodeState, chunk: torch.Tensor, valid: torch.Tensor | None) -> None:
        """Run the decoder on a new chunk and keep, per episode, the output at its last valid token (where the
        next action dimension is read). `valid=None`: every token is valid.

        A single episode drops its invalid tokens (objects not visible in a view) instead of masking them:
        nothing ever attends to them, so the outputs are the same, and its sequence then has no padding at all,
        so a one-token call needs no attention mask and its output is simply the last one."""
        if chunk.shape[0] == 1 and valid is not None:
            chunk, valid = chunk[:, valid[0]], None
            if chunk.shape[1] == 0:
                return
        b, n = chunk.shape[:2]
        new_keys = torch.ones(b, n, dtype=torch.bool, device=chunk.device) if valid is None else valid
        state.key_valid = torch.cat([state.key_valid, new_keys], dim=1)
        if state.cache is not None:
            if n == 1 and valid is None:  # a new valid last token may see every valid key: no causal part
                mask = None if b == 1 else state.key_valid[:, None]
            else:
                mask = causal_mask(state.key_valid, n)
            h = self.decoder(chunk, mask, state.memory, state.memory_mask, state.cache)
        else:
            state.history.append(chunk)
            full = torch.cat(state.history, dim=1)
            h = self.decoder(full, causal_mask(state.key_valid, full.shape[1]), state.memory, state.memory_mask)
            h = h[:, -n:]
        if valid is None:
            state.last_hidden = h[:, -1].to(state.last_hidden.dtype)
            return
        last = (valid.long() * torch.arange(1, n + 1, device=valid.device)).argmax(1)
        picked = h[torch.arange(b, device=h.device), last].to(state.last_hidden.dtype)
        state.last_hidden = torch.where(valid.any(1)[:, None], picked, state.last_hidden)

    # ------------------------------------------------------------------------------------- checkpoints

    def save_pretrained(self, directory: str | Path, include_prompt_lm: bool = True) -> None:
        """config.json + model.safetensors + their checksums.json. Without the LM the file is small and the LM
        reloads from its package/path; with it (default) a reload is bit-identical even if the LM files change.
        The same weights give the same bytes in every process (`deterministic_safetensors`), so a checkpoint's
        fingerprint names its weights, not the process that wrote them."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        state = {
            k: v.detach().cpu().clone().contiguous()
            for k, v in self.state_dict().items()
            if include_prompt_lm or not k.startswith(LM_PREFIX)
        }
        metadata = {"format": WEIGHTS_FORMAT, "include_prompt_lm": str(include_prompt_lm)}
        (directory / "model.safetensors").write_bytes(deterministic_safetensors(state, metadata))
        self.config.save(directory / "config.json")
        write_checksums(directory, POLICY_FILES)

    @classmethod
    def from_pretrained(
        cls, directory: str | Path, config: PolicyConfig | None = None, map_location: str = "cpu", verify: bool = True
    ) -> Policy:
        """Load a `save_pretrained` directory. Passing `config` loads the weights into that config instead
        and fails, naming keys and shapes, if they do not fit. Whatever loads a policy (evaluation, `--init`)
        gets the same checks: a missing or unreadable file is DamagedError (exit 3) naming it, both files must
        match the sha256 the folder records (checksums.json, or an older training checkpoint's
        trainer_state.json), since a flipped byte in the weights would otherwise load silently as another policy,
        and every weight must be finite. A folder without a record is refused too, unless `verify=False` or the
        environment sets MIDAS_SKIP_CHECKSUMS=1 (which skips only that refusal)."""
        directory = Path(directory)
        for name in POLICY_FILES:
            if not (directory / name).is_file():
                raise DamagedError(f"checkpoint {directory} is incomplete: {name} missing")
        sums = recorded_sha256(directory) if verify else None
        if sums is not None:
            check_sha256(directory, sums, POLICY_FILES)
        elif verify and os.environ.get(SKIP_ENV) != "1":
            raise DamagedError(
                f"checkpoint {directory} has no checksum record (checksums.json), so a damaged file would load "
                f"as another policy; if its files are the ones you mean, record them with `python -m midas.files "
                f"record {directory}` (or set {SKIP_ENV}=1 to load it unchecked)"
            )
        try:
            config = config or PolicyConfig.load(directory / "config.json")
            state = load_file(directory / "model.safetensors", device=map_location)
        except (UnicodeDecodeError, json.JSONDecodeError, SafetensorError) as err:
            name = "model.safetensors" if isinstance(err, SafetensorError) else "config.json"
            raise DamagedError(f"checkpoint {directory} is damaged: {name} ({err})") from err
        bad = next((k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()), None)
        if bad is not None:
            raise DamagedError(
                f"checkpoint {directory} holds non-finite weights ({bad}): it was saved from a diverged run; "
                "use an earlier checkpoint of that run"
            )
        has_lm = any(k.startswith(LM_PREFIX) for k in state)
        policy = cls(config, load_lm=not has_lm)
        policy.load_weights(state, allow_missing_lm=not has_lm)
        return policy

    def load_weights(self, state: dict[str, torch.Tensor], allow_missing_lm: bool = False) -> None:
        own = self.state_dict()
        missing = [k for k in own if k not in state and not (allow_missing_lm and k.startswith(LM_PREFIX))]
        unexpected = [k for k in state if k not in own]
        shapes = [
            f"{k}: checkpoint {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
            for k in state
            if k in own and state[k].shape != own[k].shape
        ]
        if missing or unexpected or shapes:
            raise ValueError(
                "checkpoint does not fit this PolicyConfig:\n"
                f"  missing keys: {missing}\n  unexpected keys: {unexpected}\n"
                f"  shape mismatches: {shapes}"
            )
        self.load_state_dict(state, strict=False)


def deterministic_safetensors(tensors: dict[str, torch.Tensor], metadata: dict[str, str]) -> bytes:
    """A safetensors file's bytes with `metadata` in sorted key order. safetensors writes its metadata map in an
    order that differs from process to process, so identical weights would give different files (and
    fingerprints); the tensors' entries it already orders. The header is 8 bytes of little-endian length, then
    compact JSON padded with spaces to a multiple of 8 (the file format's alignment), then the data."""
    raw = safetensors_save(tensors)
    n = int.from_bytes(raw[:8], "little")
    entries = json.loads(raw[8 : 8 + n])
    header = json.dumps(
        {"__metadata__": dict(sorted(metadata.items())), **entries}, separators=(",", ":"), ensure_ascii=False
    ).encode()
    header += b" " * (-len(header) % 8)
    return len(header).to_bytes(8, "little") + header + raw[8 + n :]


def count_parameters(module: nn.Module, exclude_prompt_lm: bool = True) -> int:
    """Parameter count; by default without the pretrained prompt LM (VIMA's and the paper's practice)."""
    return sum(
        p.numel() for name, p in module.named_parameters() if not (exclude_prompt_lm and name.startswith(LM_PREFIX))
    )
