"""Evaluation seeds and counts: refused before any episode runs unless they make a test result (issue 40)."""

from __future__ import annotations

import pytest

from midas.cli import main
from midas.contract import EVAL_SEED_BASE
from midas.errors import ConfigError
from midas.evaluate.runner import evaluate
from midas.evaluate.settings import MAX_EPISODES_PER_TASK, EvalSettings


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--seed", "5"], "--seed 5 is inside the training seed range (below 10000000)"),
        (["--seed", "-1"], "seed_base must be >= 0, got -1"),
        (["--episodes-per-task", str(10**12)], "--episodes-per-task must be in [1, 1,000,000]"),
        (["--seed", str(2**32 - 5), "--episodes-per-task", "10"], "passes 2**32"),
    ],
)
def test_eval_refuses_training_negative_and_absurd_seeds_before_any_work(tmp_path, capsys, flags, message):
    out = tmp_path / "out"
    argv = ["eval", "--policy", "oracle", "--partition", "L1", "--tasks", "T1", "--out", str(out), *flags]
    assert main(argv) == 2
    assert message in _one_line(capsys)
    assert not out.exists()


def test_training_seeds_run_only_when_allowed_and_results_json_says_so(tmp_path):
    with pytest.raises(ConfigError, match="--allow-training-seeds"):
        EvalSettings(seed_base=0)
    results = evaluate(
        "oracle", "L1", "T1", episodes_per_task=1, workers=0, seed_base=5, allow_training_seeds=True, progress=False
    )
    settings = results["settings"]
    assert settings["allow_training_seeds"] is True and "not a test result" in settings["seeds"]
    default = EvalSettings().described("oracle", "oracle", "now", None, None)
    assert default["allow_training_seeds"] is False and "not a test result" not in default["seeds"]
    assert EvalSettings(seed_base=EVAL_SEED_BASE, episodes_per_task=MAX_EPISODES_PER_TASK).seed_base == EVAL_SEED_BASE
