"""The multimodal-prompt policy: MIDAS and its baselines (VIMA, Gato OBJ, encoder-decoder MIDAS) as configs.

Training calls `collate(samples, ActionTokenizer(...), PromptTokenizer.from_config(cfg))` and
`Policy(cfg)(batch).loss`; evaluation calls `load_policy(dir)` (a `PolicyRunner`) and its `reset_batch` / `act_batch`."""

from midas.policy.actions import ActionTokenizer
from midas.policy.collate import Batch, collate
from midas.policy.config import PRESETS, PolicyConfig, preset
from midas.policy.inference import PolicyRunner, load_policy
from midas.policy.model import Policy, PolicyOutput, count_parameters
from midas.policy.prompt_encoder import PromptTokenizer

__all__ = ["ActionTokenizer", "Batch", "collate", "PRESETS", "PolicyConfig", "preset", "PolicyRunner", "load_policy", "Policy",
           "PolicyOutput", "count_parameters", "PromptTokenizer"]
