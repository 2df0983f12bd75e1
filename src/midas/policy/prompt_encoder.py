"""Multimodal prompt encoder (MIDAS Fig. 2b): a pretrained LM over interleaved words and object tokens, plus
the residual connection (RC) that adds the object tokens back onto the LM's output.

Why RC: the LM never saw images, so fine visual detail (an object's rotation, needed by Twist) can wash out
in its layers; adding the input object tokens to its outputs keeps that detail (spec/midas.md, Model 2).

The text side (`PromptTokenizer`, used by collate in data workers) is in prompt_tokenizer.py, so that only the
policy, not the data path, imports the LM's model classes. The LM always loads from local files."""

from __future__ import annotations

import torch
import torch.nn as nn
from transformers import AutoConfig, BertModel, PreTrainedModel, T5EncoderModel
from transformers.utils import logging as hf_logging

from midas.policy.config import PolicyConfig
from midas.policy.prompt_tokenizer import lm_path, load_local


def _load_lm(config: PolicyConfig, pretrained: bool) -> PreTrainedModel:
    """BertModel for MiniLM (and "none"), T5EncoderModel for T5. `pretrained=False` builds the architecture
    only, for when a checkpoint carries the LM weights anyway or only shapes are needed."""
    path = lm_path(config)
    model_cls = T5EncoderModel if config.prompt_encoder == "t5" else BertModel
    kwargs = {} if model_cls is T5EncoderModel else {"add_pooling_layer": False}
    if pretrained:
        # Quiet: the load report would list the MiniLM pooler we deliberately drop (it is never used).
        verbosity, bar = hf_logging.get_verbosity(), hf_logging.is_progress_bar_enabled()
        hf_logging.set_verbosity_error()
        hf_logging.disable_progress_bar()
        try:
            return load_local(model_cls.from_pretrained, path, **kwargs)
        finally:
            hf_logging.set_verbosity(verbosity)
            if bar:
                hf_logging.enable_progress_bar()
    return model_cls(load_local(AutoConfig.from_pretrained, path), **kwargs)


class PromptEncoder(nn.Module):
    """(word ids, object tokens, where the objects are) -> prompt tokens of the policy width."""

    def __init__(self, config: PolicyConfig, pretrained: bool = True) -> None:
        super().__init__()
        self.lm = _load_lm(config, pretrained)
        width = self.lm.config.hidden_size if hasattr(self.lm.config, "hidden_size") else self.lm.config.d_model
        self.run_lm = config.prompt_encoder != "none"
        self.residual = bool(config.residual_connection)
        self.freeze = config.lm_freeze
        self.input_grad = config.lm_input_grad
        # Object tokens enter the LM in its own width (Frozen-style), as VIMA's E -> 768 MLP does.
        self.obj_proj = nn.Sequential(nn.Linear(config.embed_dim, width), nn.ReLU(), nn.Linear(width, width))
        self.out_proj = nn.Linear(width, config.embed_dim, bias=False)
        self._apply_freeze(config)

    def _apply_freeze(self, config: PolicyConfig) -> None:
        if config.lm_freeze == "trainable":
            return
        self.lm.requires_grad_(False)
        if config.lm_freeze == "last_k":
            encoder = self.lm.encoder
            layers = encoder.layer if hasattr(encoder, "layer") else encoder.block
            for layer in layers[len(layers) - config.lm_train_last_k :]:
                layer.requires_grad_(True)
            if hasattr(encoder, "final_layer_norm"):  # T5's last norm belongs to the trained top
                encoder.final_layer_norm.requires_grad_(True)

    def train(self, mode: bool = True) -> PromptEncoder:
        """A fully frozen LM stays in eval mode: its dropout would only add noise to fixed features."""
        super().train(mode)
        if self.freeze == "frozen":
            self.lm.eval()
        return self

    def forward(
        self, word_ids: torch.Tensor, obj_tokens: torch.Tensor, is_obj: torch.Tensor, valid: torch.Tensor
    ) -> torch.Tensor:
        """word_ids long (B, P), obj_tokens (B, P, E) (ignored where not is_obj), is_obj/valid bool (B, P)
        -> (B, P, E). Gradients flow through a frozen LM into the object tokens, unless `lm_input_grad` is off: then
        the LM reads detached inputs with autograd off, and the object tokens' gradient takes the residual path only."""
        words = self.lm.get_input_embeddings()(word_ids)
        objs = self.obj_proj(obj_tokens)
        is_obj = is_obj.unsqueeze(-1)
        x = torch.where(is_obj, objs.to(words.dtype), words)
        if not self.run_lm:
            h = x
        elif self.input_grad:
            h = self.lm(inputs_embeds=x, attention_mask=valid.long()).last_hidden_state
        else:
            with torch.no_grad():
                h = self.lm(inputs_embeds=x.detach(), attention_mask=valid.long()).last_hidden_state
        if self.residual:
            h = h + torch.where(is_obj, objs.to(h.dtype), torch.zeros_like(h))
        return self.out_proj(h)
