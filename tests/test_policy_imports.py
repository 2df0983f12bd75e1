"""`midas.policy` split by weight: what a DataLoader worker imports to collate (config, tokenizers, collate) loads
no model, so no import circle runs through config.py, and no transformers model class (only the tokenizer side
of transformers); `python -m midas.policy` still prints the preset table."""

from __future__ import annotations

import json
import subprocess
import sys

# Run in a fresh interpreter: this test process has long imported the model.
PROBE = """
import json, sys
import midas.policy.collate, midas.policy.config, midas.policy.actions
from midas.policy.prompt_tokenizer import PromptTokenizer, minilm_path
from midas.policy import PromptTokenizer as Exported
from midas.policy.collate import collate
assert callable(collate) and Exported is PromptTokenizer
PromptTokenizer(str(minilm_path())).segments("Put the {a} into the {b}.")
print(json.dumps(sorted(sys.modules)))
"""


MODEL_MODULES = (
    "midas.policy.model",
    "midas.policy.prompt_encoder",
    "midas.policy.inference",
    "transformers.modeling_utils",
)


def _model_modules(modules: list[str]) -> list[str]:
    """Modules that define models: the policy's own, transformers' base model class and any architecture's
    modeling file. `transformers.models.auto.modeling_auto` is only the name registry that importing
    AutoTokenizer pulls in; it defines no model."""
    return [
        m
        for m in modules
        if m in MODEL_MODULES
        or (
            m.startswith("transformers.models.") and ".modeling_" in m and m != "transformers.models.auto.modeling_auto"
        )
    ]


def test_collate_and_tokenizers_import_no_model() -> None:
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=120, check=True)
    modules = json.loads(out.stdout.strip().splitlines()[-1])
    assert "midas.policy.collate" in modules and "transformers" in modules
    assert _model_modules(modules) == []


def test_preset_table_prints_from_the_package_main() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "midas.policy"], capture_output=True, text=True, timeout=120, check=True
    )
    lines = out.stdout.strip().splitlines()
    assert lines[0].split()[0] == "preset" and [line.split()[0] for line in lines[1:]][:2] == ["2M", "4M"]
