"""The multimodal-prompt policy: MIDAS and its baselines (VIMA, Gato OBJ, encoder-decoder MIDAS) as configs.

Training calls `midas.policy.collate.collate(samples, ActionTokenizer(...), PromptTokenizer.from_config(cfg))` and
`Policy(cfg)(batch).loss`; evaluation calls `load_policy(dir)` (a `PolicyRunner`) and its `reset_batch` /
`act_batch`, which drive `Policy.start` / `Policy.decode_step`.

Every name but the config's loads on first use: importing `midas.policy.collate` in a data worker runs this file
first, and it must not pull in the model (and with it the LM's transformers model classes) for a worker that only
collates; importing `midas.policy.config` (a training config does) must not pull in torch."""

from __future__ import annotations

import importlib
from typing import Any

from midas.policy.config import PRESETS, PolicyConfig, preset

_HOMES = {
    "ActionTokenizer": "actions",
    "Batch": "collate",
    "ObservationInputs": "collate",
    "PromptInputs": "collate",
    "PromptTokenizer": "prompt_tokenizer",
    "PolicyRunner": "inference",
    "load_policy": "inference",
    "DecodeState": "model",
    "Policy": "model",
    "PolicyOutput": "model",
    "count_parameters": "model",
}
__all__ = ["PRESETS", "PolicyConfig", "preset", *_HOMES]


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module 'midas.policy' has no attribute {name!r}")
    return getattr(importlib.import_module(f"midas.policy.{_HOMES[name]}"), name)
