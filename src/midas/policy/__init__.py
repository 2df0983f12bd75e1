"""The multimodal-prompt policy: MIDAS and its baselines (VIMA, Gato OBJ, encoder-decoder MIDAS) as configs.

Training calls `collate(samples, ActionTokenizer(...), PromptTokenizer.from_config(cfg))` and
`Policy(cfg)(batch).loss`; evaluation calls `load_policy(dir)` (a `PolicyRunner`) and its `reset_batch` /
`act_batch`, which drive `Policy.start` / `Policy.decode_step`.

The model's names load on first use: importing `midas.policy.collate` in a data worker runs this file first, and
it must not pull in the model (and with it the LM's transformers model classes) for a worker that only collates."""

from __future__ import annotations

import importlib
from typing import Any

from midas.policy.actions import ActionTokenizer
from midas.policy.collate import Batch, ObservationInputs, PromptInputs, collate
from midas.policy.config import PRESETS, PolicyConfig, preset
from midas.policy.prompt_tokenizer import PromptTokenizer

_MODEL_HOMES = {
    "PolicyRunner": "inference",
    "load_policy": "inference",
    "DecodeState": "model",
    "Policy": "model",
    "PolicyOutput": "model",
    "count_parameters": "model",
}
__all__ = [
    "ActionTokenizer",
    "Batch",
    "ObservationInputs",
    "PromptInputs",
    "collate",
    "PRESETS",
    "PolicyConfig",
    "preset",
    "PromptTokenizer",
    *_MODEL_HOMES,
]


def __getattr__(name: str) -> Any:
    if name not in _MODEL_HOMES:
        raise AttributeError(f"module 'midas.policy' has no attribute {name!r}")
    return getattr(importlib.import_module(f"midas.policy.{_MODEL_HOMES[name]}"), name)
